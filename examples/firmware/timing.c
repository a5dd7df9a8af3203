/* Worst-case timing of mk_control_f32 on the Cortex-M4F (QEMU): every path of the control
 * step, 1000 random inputs each, each call between a marker of its path (mk_mark_<path>)
 * and mk_mark_end, for counting instructions (make timing). The inputs come from a seeded
 * xorshift32 generator; each call must return its path's code, else the program reports a
 * FAULT and exits 1.
 *
 * Paths: robust (eps > 0, code 0), original (eps = 0, |eta123| >= 0.05, code 0), nonfinite
 * (one input of 25 NaN or +-inf, code 1), singular (original law, eta123 = 0, code 2),
 * eps (eps neither 0 nor > 0, code 3), overflow (velocities near 1e18, code 4), null (a NULL
 * pointer, code 5), input_map (the swing angle inside the guard band about alpha*, q != 0,
 * code 6; alpha* = 2.0857977518363855 rad is the paper's robot's, as in generated/). */
#include <stdint.h>
#include <stdio.h>

#include "mk_controller.h"

#define CALLS 1000
#define ALPHA_STAR 2.0857977518363855f

void mk_mark_robust(void);
void mk_mark_original(void);
void mk_mark_nonfinite(void);
void mk_mark_singular(void);
void mk_mark_eps(void);
void mk_mark_overflow(void);
void mk_mark_null(void);
void mk_mark_input_map(void);
void mk_mark_end(void);
__attribute__((noinline)) void mk_mark_robust(void) { __asm__ volatile("" ::: "memory"); }
__attribute__((noinline)) void mk_mark_original(void) { __asm__ volatile("" ::: "memory"); }
__attribute__((noinline)) void mk_mark_nonfinite(void) { __asm__ volatile("" ::: "memory"); }
__attribute__((noinline)) void mk_mark_singular(void) { __asm__ volatile("" ::: "memory"); }
__attribute__((noinline)) void mk_mark_eps(void) { __asm__ volatile("" ::: "memory"); }
__attribute__((noinline)) void mk_mark_overflow(void) { __asm__ volatile("" ::: "memory"); }
__attribute__((noinline)) void mk_mark_null(void) { __asm__ volatile("" ::: "memory"); }
__attribute__((noinline)) void mk_mark_input_map(void) { __asm__ volatile("" ::: "memory"); }
__attribute__((noinline)) void mk_mark_end(void) { __asm__ volatile("" ::: "memory"); }

enum { ROBUST, ORIGINAL, NONFINITE, SINGULAR, EPS, OVERFLOW, NULLPTR, INPUT_MAP, PATHS };
static void (*const MARK[PATHS])(void) = {mk_mark_robust, mk_mark_original, mk_mark_nonfinite,
                                          mk_mark_singular, mk_mark_eps, mk_mark_overflow,
                                          mk_mark_null, mk_mark_input_map};
static const int CODE[PATHS] = {MK_OK, MK_OK, MK_ERR_NONFINITE_INPUT, MK_ERR_SINGULAR,
                                MK_ERR_INVALID_EPS, MK_ERR_NONFINITE_OUTPUT, MK_ERR_NULL,
                                MK_ERR_INPUT_MAP_SINGULAR};

static uint32_t state = 14u;

static float uniform(float lo, float hi)
{
  state ^= state << 13;
  state ^= state >> 17;
  state ^= state << 5;
  return lo + (hi - lo) * (float)(state >> 8) * (1.0f / 16777216.0f);
}

struct inputs {
  float s[8], q, ref[8], gains[6], eps[2];
};

static void draw(struct inputs *in, int path)
{
  static const float gains[6] = {7.0f, 20.0f, 20.0f, 7.0f, 20.0f, 20.0f};
  float *all[5];
  int i;
  do {
    for (i = 0; i < 4; ++i) {
      in->s[i] = uniform(-5.0f, 5.0f);
    }
    in->s[4] = uniform(-1.5f, 1.5f);
    for (i = 5; i < 8; ++i) {
      in->s[i] = uniform(-1.5f, 1.5f);
    }
  } while (in->s[5] + in->s[6] + in->s[7] < 0.05f && in->s[5] + in->s[6] + in->s[7] > -0.05f);
  in->q = uniform(-5.0f, 5.0f);
  for (i = 0; i < 8; ++i) {
    in->ref[i] = uniform(-1.0f, 1.0f);
  }
  for (i = 0; i < 6; ++i) {
    in->gains[i] = gains[i] * uniform(0.5f, 1.5f);
  }
  in->eps[0] = uniform(1e-3f, 0.1f);
  in->eps[1] = uniform(1e-3f, 0.1f);
  if (path == ORIGINAL || path == SINGULAR) {
    in->eps[0] = in->eps[1] = 0.0f;
  }
  if (path == SINGULAR) {
    in->s[7] = -(in->s[5] + in->s[6]);
  }
  if (path == EPS) {
    in->eps[(int)(uniform(0.0f, 1.99f))] = uniform(0.0f, 1.0f) < 0.5f ? 0.0f : -0.01f;
  }
  if (path == OVERFLOW) {
    in->s[5] = in->s[6] = in->s[7] = uniform(1e18f, 4e18f);
  }
  if (path == INPUT_MAP) {
    in->s[4] = (uniform(0.0f, 1.0f) < 0.5f ? ALPHA_STAR : -ALPHA_STAR)
               + uniform(-0.5f, 0.5f) * MK_INPUT_MAP_TOL_F32;
  }
  if (path == NONFINITE) {
    static const float bad[3] = {0.0f, 0.0f, 0.0f};
    const int which = (int)uniform(0.0f, 24.99f);
    const float value = bad[0] / bad[1]; /* NaN, computed at run time */
    all[0] = in->s;
    all[1] = &in->q;
    all[2] = in->ref;
    all[3] = in->gains;
    all[4] = in->eps;
    if (which < 8) {
      all[0][which] = value;
    } else if (which == 8) {
      *all[1] = uniform(0.0f, 1.0f) < 0.5f ? 1.0f / bad[2] : -1.0f / bad[2];
    } else if (which < 17) {
      all[2][which - 9] = value;
    } else if (which < 23) {
      all[3][which - 17] = -1.0f / bad[2];
    } else {
      all[4][which - 23] = value;
    }
  }
}

int main(void)
{
  struct inputs in;
  float u[2], qdot;
  int path, k, code;
  for (path = 0; path < PATHS; ++path) {
    for (k = 0; k < CALLS; ++k) {
      draw(&in, path);
      MARK[path]();
      code = mk_control_f32(in.s, in.q, in.ref, in.gains, in.eps, path == NULLPTR ? NULL : u,
                            &qdot);
      mk_mark_end();
      if (code != CODE[path]) {
        printf("FAULT: path %d call %d returned %d, not %d\n", path, k, code, CODE[path]);
        return 1;
      }
    }
  }
  printf("timing: %d paths x %d calls\n", PATHS, CALLS);
  return 0;
}
