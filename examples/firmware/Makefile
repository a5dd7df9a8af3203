# Firmware example for a Cortex-M4F (QEMU mps2-an386), and the same main.c on the host.
#   make qemu     build, run under QEMU (with a timeout), print the result and the
#                 instructions per mk_control_f32 call
#   make host     build and run main.c natively
#   make report   footprint (.text/.data/.bss at -O2 and -Os), stack per API function,
#                 instructions per control call, controller code linked into the image
# LAW=robust (default): mk_control_f32, the paper's robust law; LAW=extended: mk_ext_step_f32,
# the extended law (docs/extended-law.md), built into build-extended/ by default.
GENERATED ?= ../../generated
include $(GENERATED)/mk_controller.mk

LAW     ?= robust
ifeq ($(LAW),extended)
LAW_FLAGS := -DMK_LAW_EXTENDED
BUILD   ?= build-extended
else ifeq ($(LAW),robust)
LAW_FLAGS :=
else
$(error LAW=$(LAW): must be robust or extended)
endif
BUILD   ?= build
CC      := arm-none-eabi-gcc
SIZE    := arm-none-eabi-size
NM      := arm-none-eabi-nm
QEMU    := qemu-system-arm
TIMEOUT ?= 120
CPU     := -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard
WARN    := -Wall -Wextra -Werror -Wfloat-conversion -Wdouble-promotion
EXTRA_CFLAGS ?=
CFLAGS  := $(CPU) -O2 $(WARN) -std=c99 $(MK_CONTROLLER_CPPFLAGS) $(EXTRA_CFLAGS)
LDFLAGS := $(CPU) -T mps2_an386.ld --specs=nano.specs --specs=rdimon.specs -Wl,--gc-sections
QEMU_RUN := $(QEMU) -M mps2-an386 -nographic -monitor none -serial none \
            -semihosting-config enable=on,target=native

.PHONY: all qemu host report clean
.DELETE_ON_ERROR:
all: $(BUILD)/firmware.elf $(BUILD)/count.elf

$(BUILD):
	mkdir -p $(BUILD)

# -ffunction-sections: the image links only the API functions it calls (--gc-sections).
$(BUILD)/controller.o: $(MK_CONTROLLER_SRCS_F32) $(GENERATED)/mk_controller.h | $(BUILD)
	$(CC) $(CFLAGS) $(MK_CONTROLLER_OWN_CFLAGS) -ffunction-sections -fstack-usage -c $< -o $@

$(BUILD)/firmware.o: main.c $(GENERATED)/mk_controller.h | $(BUILD)
	$(CC) $(CFLAGS) $(LAW_FLAGS) -c $< -o $@

$(BUILD)/count.o: main.c $(GENERATED)/mk_controller.h | $(BUILD)
	$(CC) $(CFLAGS) $(LAW_FLAGS) -DMK_COUNT_STEPS=20 -c $< -o $@

$(BUILD)/startup.o: startup.c | $(BUILD)
	$(CC) $(CPU) -O2 -Wall -Wextra -Werror -c $< -o $@

$(BUILD)/%.elf: $(BUILD)/%.o $(BUILD)/controller.o $(BUILD)/startup.o mps2_an386.ld
	$(CC) $(LDFLAGS) $(BUILD)/$*.o $(BUILD)/controller.o $(BUILD)/startup.o -o $@ -lm

# Instructions per mk_control_f32 call: QEMU logs every executed instruction (-singlestep);
# count those between entering mk_marker_begin and entering mk_marker_end, per call.
$(BUILD)/instructions.txt: $(BUILD)/count.elf
	timeout $(TIMEOUT) $(QEMU_RUN) -singlestep -d exec,nochain -D $(BUILD)/exec.log \
	  -kernel $< > /dev/null
	begin=$$($(NM) $< | awk '$$3 == "mk_marker_begin" {print $$1}'); \
	end=$$($(NM) $< | awk '$$3 == "mk_marker_end" {print $$1}'); \
	awk -v b="$$begin" -v e="$$end" ' \
	  /^Trace/ { split($$0, f, "/"); pc = f[2]; \
	    if (pc ~ b "$$") { on = 1; n = 0; next } \
	    if (pc ~ e "$$" && on) { on = 0; calls++; total += n; if (n > worst) worst = n; next } \
	    if (on) n++ } \
	  END { if (!calls) exit 1; \
	    printf "instructions_per_control_step=%d (mean %.1f over %d calls, markers excluded)\n", \
	      worst, total / calls, calls }' $(BUILD)/exec.log > $@
	rm -f $(BUILD)/exec.log

qemu: $(BUILD)/firmware.elf $(BUILD)/instructions.txt
	timeout $(TIMEOUT) $(QEMU_RUN) -kernel $(BUILD)/firmware.elf
	cat $(BUILD)/instructions.txt

$(BUILD)/host_main: main.c $(MK_CONTROLLER_SRCS_F32) $(GENERATED)/mk_controller.h | $(BUILD)
	gcc -std=c99 -O2 -Wall -Wextra -Werror $(LAW_FLAGS) $(MK_CONTROLLER_CPPFLAGS) main.c \
	  $(MK_CONTROLLER_SRCS_F32) -o $@ -lm

host: $(BUILD)/host_main
	$(BUILD)/host_main

report: $(BUILD)/controller.o $(BUILD)/instructions.txt $(BUILD)/firmware.elf
	@for opt in -O2 -Os; do \
	  $(CC) $(CPU) $$opt $(WARN) $(MK_CONTROLLER_CPPFLAGS) $(MK_CONTROLLER_OWN_CFLAGS) \
	    -c $(MK_CONTROLLER_SRCS_F32) \
	    -o $(BUILD)/controller$$opt.o; \
	  echo "controller objects at $$opt (bytes):"; $(SIZE) $(BUILD)/controller$$opt.o; \
	done
	@echo "worst stack per function at -O2 (bytes), from -fstack-usage:"
	@cat $(BUILD)/controller.su
	@$(NM) -S -t d $(BUILD)/firmware.elf | awk '$$3 ~ /^[tT]$$/ && $$4 ~ /^mk_/ \
	  && $$4 !~ /^mk_(marker|dynamics|kernel_dynamics)/ { n += $$2; names = names " " $$4 } \
	  END { printf "controller_text_linked=%d bytes (LAW=$(LAW), the plant mk_dynamics_f32 not counted:%s)\n", n, names }'
	@cat $(BUILD)/instructions.txt

clean:
	rm -rf $(BUILD)
