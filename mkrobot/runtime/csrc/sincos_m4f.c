/* Cortex-M4F instruction counts (QEMU): mk_sincosf (codegen/sincos.py, in sincos_emitted.h)
 * against newlib's sinf + cosf on the same arguments, each call between marker functions:
 * mk_marker_begin/mk_marker_end around mk_sincosf, mk_marker_begin2/mk_marker_end2 around
 * sinf and cosf. Arguments: 10 body angles (|x| <= 1) and 10 headings (|x| <= 100). */
#include <stdint.h>

#include "sincos_emitted.h"

float sinf(float);
float cosf(float);
void mk_marker_begin(void);
void mk_marker_end(void);
void mk_marker_begin2(void);
void mk_marker_end2(void);
__attribute__((noinline)) void mk_marker_begin(void) { __asm__ volatile("" ::: "memory"); }
__attribute__((noinline)) void mk_marker_end(void) { __asm__ volatile("" ::: "memory"); }
__attribute__((noinline)) void mk_marker_begin2(void) { __asm__ volatile("" ::: "memory"); }
__attribute__((noinline)) void mk_marker_end2(void) { __asm__ volatile("" ::: "memory"); }

static volatile float sink;
static const float ARGS[20] = {0.0f, 0.05f, -0.12f, 0.31f, -0.47f, 0.6f, -0.73f, 0.85f,
                               -0.93f, 1.0f, 1.7f, -2.9f, 4.4f, -7.3f, 12.6f, -19.2f,
                               33.3f, -47.9f, 71.5f, -99.1f};

int main(void)
{
  int i;
  float s, c;
  for (i = 0; i < 20; ++i) {
    volatile float x = ARGS[i];
    float xv = x;
    mk_marker_begin();
    mk_sincosf(xv, &s, &c);
    mk_marker_end();
    sink = s + c;
    mk_marker_begin2();
    s = sinf(xv);
    c = cosf(xv);
    mk_marker_end2();
    sink = s + c;
  }
  return 0;
}
