/* Cortex-M4F startup for QEMU's mps2-an386: vector table, FPU on, fault handlers that
 * report over semihosting and exit non-zero, then newlib's _start (rdimon). */
#include <stdint.h>

extern void _start(void);
extern uint32_t __stack;

void Reset_Handler(void);
void Fault_Handler(void);

/* ARM semihosting: operation in r0, argument in r1, BKPT 0xAB. */
static int semihost(int op, const void *arg)
{
  register int r0 __asm__("r0") = op;
  register const void *r1 __asm__("r1") = arg;
  __asm__ volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
  return r0;
}

void Fault_Handler(void)
{
  semihost(0x04, "FAULT: the processor took a fault exception (HardFault/MemManage/BusFault/"
                 "UsageFault/NMI)\n");
  /* SYS_EXIT with ADP_Stopped_RunTimeErrorUnknown: QEMU exits with status 1. */
  semihost(0x18, (const void *)0x20024);
  for (;;) {
  }
}

void Reset_Handler(void)
{
  /* Full access to CP10 and CP11 (the FPU) before any floating-point instruction. */
  *(volatile uint32_t *)0xE000ED88u |= 0xFu << 20;
  __asm__ volatile("dsb\n\tisb" ::: "memory");
  _start();
  for (;;) {
  }
}

__attribute__((section(".isr_vector"), used))
const uintptr_t vector_table[16] = {
  (uintptr_t)&__stack,        /* initial stack pointer */
  (uintptr_t)Reset_Handler,   /* reset */
  (uintptr_t)Fault_Handler,   /* NMI */
  (uintptr_t)Fault_Handler,   /* HardFault */
  (uintptr_t)Fault_Handler,   /* MemManage */
  (uintptr_t)Fault_Handler,   /* BusFault */
  (uintptr_t)Fault_Handler,   /* UsageFault */
  0, 0, 0, 0,
  (uintptr_t)Fault_Handler,   /* SVCall */
  (uintptr_t)Fault_Handler,   /* DebugMonitor */
  0,
  (uintptr_t)Fault_Handler,   /* PendSV */
  (uintptr_t)Fault_Handler,   /* SysTick */
};
