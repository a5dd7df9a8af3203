/* Processor-in-the-loop demo: the robust law on the paper's narrow ellipse, 25 s at 1 kHz,
 * through the f32 API only, against the plant integrated in float with mk_dynamics_f32.
 *
 * Per sample k (t = k Ts): reference from the trajectory's formulas, u = control(s, q),
 * the plant advanced by one RK4 step of Ts with u held, q advanced by Euler with qdot.
 * Prints one line: final_error=<m> max_error=<m> steps=<n>. Exit status 0, or 2 when a
 * control step or the plant reports an error. Builds for the Cortex-M4F and for the host.
 *
 * With -DMK_LAW_EXTENDED (make LAW=extended) the controller is the extended law instead
 * (docs/extended-law.md): mk_ext_step_f32 with integral action and the disturbance observer
 * at their default settings (integral pole 0.5176 1/s, observer bandwidth 75.86 rad/s, no
 * torque limit), its state initialized by mk_ext_init_f32 and advanced by the step itself.
 *
 * Generated for a robot's description (make ROBOT=F.toml: its header defines
 * MK_CONTROLLER_STATE_SIZE, the body point's API; docs/outputs.md), the controller is
 * mk_controller_rate_f32 with the design's gains (MK_DESIGN_GAINS_F32), its state (q and the
 * tracked point xi) initialized by mk_controller_init_f32 and advanced here by Euler (what
 * mk_controller_step_f32 does; outside the counted call, as q is for mk_control_f32);
 * the plant is that robot's mk_dynamics_f32 (the rigid plant of its bodies); LAW=extended
 * takes the design's extended law from the header (MK_DESIGN_EXT_GAINS_F32 and
 * MK_DESIGN_OBSERVER_BANDWIDTH_F32: mkrobot simulate --integral --observer's rule).
 *
 * With -DMK_SENSORS (make SENSORS=F.toml) the controller sees the state estimator's
 * (mk_est_step_f32 with the header's MK_EST_CONFIG_F32; docs/estimation.md), which each
 * sample reads the wheel counts floor(phi N / 2 pi) and the IMU readings of the plant's true
 * state (mk_est_readings_f32: the model's, the simulated sensors, outside the count) and the
 * torque applied over the last sample; the counted step is the estimator's and the
 * controller's together.
 *
 * With -DMK_REFERENCE_PATH (make REFERENCE=PATH.toml) the reference is the generated path's,
 * mk_reference_f32 (mk_reference.h; docs/paths.md), from the header's start state on it for
 * the path's duration and 1 s more; it also prints peak_torque=<N m> peak_swing=<rad>, and
 * the counted step includes the reference call.
 *
 * With -DMK_LOG (make LOG=F.csv: -DMK_LOG_FILE="F.csv") it also writes the run's experiment
 * log over semihosting, in the CSV format of mkrobot identify (docs/identification.md): a
 * header and a units row, then per sample t, the torque u applied until the next sample and
 * the state the controller was given (here the plant's own, without sensor noise).
 *
 * With -DMK_COUNT_STEPS=N it runs N steps only, each control call between the markers
 * mk_marker_begin and mk_marker_end, for counting instructions under QEMU.
 *
 * On the Cortex-M4F (and not counting) it also measures the stack of a control call, libm's
 * frames included: the 4 KiB below the stack pointer are painted before each call and the
 * deepest overwritten word found after it; it prints stack_bytes_per_control_step=<worst>.
 */
#include <float.h>
#include <stdint.h>
#include <stdio.h>

#include "mk_controller.h"
#ifdef MK_REFERENCE_PATH
#include "mk_reference.h"
#endif

#if defined(MK_COUNT_STEPS)
#define STEPS MK_COUNT_STEPS
#elif defined(MK_REFERENCE_PATH)
/* The path's duration and 1 s more, at 1 kHz. */
#define STEPS ((int)(MK_PATH_DURATION_F32 * 1000.0f) + 1000)
#else
#define STEPS 25000
#endif
#define SAMPLE_TIME 0.001f
#define OMEGA 0.2617993877991494f /* pi / 12 [rad/s] */

void mk_marker_begin(void);
void mk_marker_end(void);
__attribute__((noinline)) void mk_marker_begin(void) { __asm__ volatile("" ::: "memory"); }
__attribute__((noinline)) void mk_marker_end(void) { __asm__ volatile("" ::: "memory"); }

#if defined(__arm__) && !defined(MK_COUNT_STEPS)
#define MK_PAINT_WORDS 1024u
#define MK_PAINT 0xA5C3E187u

static uintptr_t stack_pointer(void)
{
  uintptr_t sp;
  __asm__ volatile("mov %0, sp" : "=r"(sp));
  return sp;
}

/* Fill MK_PAINT_WORDS words below this function's frame (unused stack) with MK_PAINT. */
static __attribute__((noinline)) uint32_t *stack_paint(void)
{
  volatile uint32_t *bottom = (volatile uint32_t *)(stack_pointer() - 64u) - MK_PAINT_WORDS;
  uint32_t i;
  for (i = 0; i < MK_PAINT_WORDS; ++i) {
    bottom[i] = MK_PAINT;
  }
  return (uint32_t *)bottom;
}

/* Bytes below top that a call overwrote (the lowest word no longer MK_PAINT). */
static uint32_t stack_used(const uint32_t *bottom, uintptr_t top)
{
  const volatile uint32_t *p = bottom;
  while ((uintptr_t)p < top && *p == MK_PAINT) {
    ++p;
  }
  return (uint32_t)(top - (uintptr_t)p);
}
#endif

float sinf(float);
float cosf(float);
float sqrtf(float);
float floorf(float);

#ifdef MK_REFERENCE_PATH
/* The generated path's reference (mk_reference_f32; make REFERENCE=PATH.toml). */
static void reference(float t, float ref[8])
{
  (void)mk_reference_f32(&mk_path_table_f32, t, ref);
}
#else
/* Narrow ellipse (cos(w t) / 60, sin(w t)) and its first three derivatives. */
static void reference(float t, float ref[8])
{
  const float w = OMEGA, w2 = OMEGA * OMEGA, w3 = OMEGA * OMEGA * OMEGA;
  const float c = cosf(w * t), s = sinf(w * t);
  ref[0] = c / 60.0f;
  ref[1] = s;
  ref[2] = -w * s / 60.0f;
  ref[3] = w * c;
  ref[4] = -w2 * c / 60.0f;
  ref[5] = -w2 * s;
  ref[6] = w3 * s / 60.0f;
  ref[7] = -w3 * c;
}
#endif

static int plant_step(float s[8], const float u[2], float h)
{
  float k[4][8], tmp[8];
  static const float stage[3] = {0.5f, 0.5f, 1.0f};
  int i, j;
  if (mk_dynamics_f32(s, u, k[0]) != MK_OK) {
    return 1;
  }
  for (j = 0; j < 3; ++j) {
    for (i = 0; i < 8; ++i) {
      tmp[i] = s[i] + stage[j] * h * k[j][i];
    }
    if (mk_dynamics_f32(tmp, u, k[j + 1]) != MK_OK) {
      return 1;
    }
  }
  for (i = 0; i < 8; ++i) {
    s[i] += h / 6.0f * (k[0][i] + 2.0f * k[1][i] + 2.0f * k[2][i] + k[3][i]);
  }
  return 0;
}

static float tracking_error(const float s[8], const float ref[8])
{
  const float dx = s[0] - ref[0], dy = s[1] - ref[1];
  return sqrtf(dx * dx + dy * dy);
}

/* "1.234567e-03" from a float, in float arithmetic only (printf would promote to double). */
static void format_sci(float x, char *out)
{
  int exponent = 0, i;
  long digits;
  if (x < 0.0f) {
    *out++ = '-';
    x = -x;
  }
  if (x > 0.0f) {
    while (x >= 10.0f) {
      x /= 10.0f;
      exponent++;
    }
    while (x < 1.0f) {
      x *= 10.0f;
      exponent--;
    }
  }
  digits = (long)(x * 1000000.0f + 0.5f);
  if (digits >= 10000000L) {
    digits /= 10;
    exponent++;
  }
  out[0] = (char)('0' + digits / 1000000L);
  out[1] = '.';
  for (i = 5; i >= 0; --i) {
    out[2 + i] = (char)('0' + digits % 10);
    digits /= 10;
  }
  out[8] = 'e';
  out[9] = exponent < 0 ? '-' : '+';
  if (exponent < 0) {
    exponent = -exponent;
  }
  out[10] = (char)('0' + exponent / 10);
  out[11] = (char)('0' + exponent % 10);
  out[12] = '\0';
}

#if defined(MK_LOG) && !defined(MK_COUNT_STEPS)
#define MK_LOGGING
#ifndef MK_LOG_FILE
#define MK_LOG_FILE "log.csv"
#endif
/* One row of the log: t = k Ts exactly (Ts = 1 ms), u, s, each float to 7 digits. */
static void log_row(FILE *file, int k, const float u[2], const float s[8])
{
  char text[16];
  int i;
  fprintf(file, "%d.%03d", k / 1000, k % 1000);
  for (i = 0; i < 2; ++i) {
    format_sci(u[i], text);
    fprintf(file, ",%s", text);
  }
  for (i = 0; i < 8; ++i) {
    format_sci(s[i], text);
    fprintf(file, ",%s", text);
  }
  fputc('\n', file);
}
#endif

#if defined(MK_LAW_EXTENDED) && !defined(MK_CONTROLLER_STATE_SIZE)
/* The paper's cubic s^3 + 20 s^2 + 20 s + 7 times (s + 0.5176), and the observer's triple
 * pole at 4 x 18.96 rad/s (mkrobot simulate --integral --observer; the defaults). */
static const mk_ext_config_f32 EXTENDED = {
    {3.622914f, 17.351183f, 30.351183f, 20.51756f, 3.622914f, 17.351183f, 30.351183f,
     20.51756f},
    {0.01f, 0.01f},
    {75.85953f, 75.85953f},
    FLT_MAX,
    0.5f,
    0.0f}; /* the torque is applied at once: no sample of delay */
#endif

#if defined(MK_LAW_EXTENDED) && defined(MK_CONTROLLER_STATE_SIZE)
/* The design's extended law (mkrobot simulate --integral --observer's rule, in the header). */
static const mk_ext_config_f32 EXTENDED = {MK_DESIGN_EXT_GAINS_F32, {0.01f, 0.01f},
                                           MK_DESIGN_OBSERVER_BANDWIDTH_F32, FLT_MAX, 0.5f,
                                           0.0f};
#endif

#ifdef MK_SENSORS
/* The simulated sensors of the true state s with the torque u acting: whole encoder counts
 * of phi1, phi2 and the IMU readings the model predicts (mk_est_readings_f32). */
static void read_sensors(const float s[8], const float u[2], const mk_est_config_f32 *config,
                         float counts[2], float gyro[3], float acc[3])
{
  int i;
  for (i = 0; i < 2; ++i) {
    counts[i] = floorf(s[2 + i] * config->counts_per_turn / 6.2831853f);
  }
  (void)mk_est_readings_f32(s, u, config, gyro, acc);
}
#endif

int main(void)
{
#ifdef MK_REFERENCE_PATH
  float s[8] = MK_PATH_INITIAL_STATE_F32;
#else
  float s[8] = {0.0f, 0.0f, -1.0f, 1.0f, 0.0f, 0.05f, 0.05f, 0.0f};
#endif
#ifdef MK_REFERENCE_PATH
  float peak_torque = 0.0f, peak_swing = 0.0f, magnitude;
  char torque_text[16], swing_text[16];
  int wheel;
#endif
#ifdef MK_LAW_EXTENDED
  mk_ext_state_f32 state;
#elif defined(MK_CONTROLLER_STATE_SIZE)
  static const float gains[6] = MK_DESIGN_GAINS_F32;
  const float eps[2] = {0.01f, 0.01f};
  mk_controller_state_f32 state, rate;
  int i;
#else
  const float gains[6] = {7.0f, 20.0f, 20.0f, 7.0f, 20.0f, 20.0f};
  const float eps[2] = {0.01f, 0.01f};
  float q = 0.0f, qdot;
#endif
  float ref[8], u[2], error, max_error = 0.0f;
  char final_text[16], max_text[16];
  int k, code;
#ifdef MK_SENSORS
  static const mk_est_config_f32 sensing = MK_EST_CONFIG_F32;
  mk_est_state_f32 estimate;
  float counts[2], gyro[3], acc[3], seen[8], applied[2] = {0.0f, 0.0f};
  int i_seen;
#define MEASURED seen
#else
#define MEASURED s
#endif
#if defined(__arm__) && !defined(MK_COUNT_STEPS)
  uint32_t *painted, stack = 0u, used;
  uintptr_t top;
#endif
#ifdef MK_LOGGING
  FILE *log_file = fopen(MK_LOG_FILE, "w");
  if (log_file == NULL) {
    printf("cannot open the log %s\n", MK_LOG_FILE);
    return 2;
  }
  fputs("t,u1,u2,x,y,phi1,phi2,alpha,eta1,eta2,eta3\n"
        "s,N m,N m,m,m,rad,rad,rad,m/s,m/s,m/s\n", log_file);
#endif
#ifdef MK_FORCE_FAULT
  __builtin_trap(); /* undefined instruction: exercises the fault handler */
#endif
#ifdef MK_SENSORS
  read_sensors(s, applied, &sensing, counts, gyro, acc);
  code = mk_est_init_f32(&estimate, s, counts, acc, &sensing);
  if (code != MK_OK) {
    printf("estimator init failed with code %d\n", code);
    return 2;
  }
  for (i_seen = 0; i_seen < 8; ++i_seen) {
    seen[i_seen] = estimate.s[i_seen];
  }
#endif
#ifdef MK_LAW_EXTENDED
  code = mk_ext_init_f32(&state, MEASURED, 0.0f);
  if (code != MK_OK) {
    printf("init failed with code %d\n", code);
    return 2;
  }
#elif defined(MK_CONTROLLER_STATE_SIZE)
  code = mk_controller_init_f32(&state, MEASURED, 0.0f);
  if (code != MK_OK) {
    printf("init failed with code %d\n", code);
    return 2;
  }
#endif
  for (k = 0; k < STEPS; ++k) {
#ifdef MK_SENSORS
    if (k > 0) {
      read_sensors(s, applied, &sensing, counts, gyro, acc);
    }
#endif
#ifndef MK_REFERENCE_PATH
    reference((float)k * SAMPLE_TIME, ref);
#else
    mk_marker_begin(); /* counted: the reference and the control step together */
    reference((float)k * SAMPLE_TIME, ref);
#endif
    error = tracking_error(s, ref);
    if (error > max_error) {
      max_error = error;
    }
#if defined(__arm__) && !defined(MK_COUNT_STEPS)
    painted = stack_paint();
    top = stack_pointer();
#endif
#ifndef MK_REFERENCE_PATH
    mk_marker_begin();
#endif
#ifdef MK_SENSORS
    code = k > 0 ? mk_est_step_f32(&estimate, counts, gyro, acc, applied, &sensing,
                                   SAMPLE_TIME, seen)
                 : MK_OK;
    if (code != MK_OK) {
      mk_marker_end();
      printf("estimator step %d failed with code %d\n", k, code);
      return 2;
    }
#endif
#ifdef MK_LAW_EXTENDED
    code = mk_ext_step_f32(&state, MEASURED, ref, &EXTENDED, SAMPLE_TIME, u);
#elif defined(MK_CONTROLLER_STATE_SIZE)
    code = mk_controller_rate_f32(&state, MEASURED, ref, gains, eps, u, &rate);
#else
    code = mk_control_f32(MEASURED, q, ref, gains, eps, u, &qdot);
#endif
    mk_marker_end();
#ifdef MK_SENSORS
    applied[0] = u[0];
    applied[1] = u[1];
#endif
#if defined(__arm__) && !defined(MK_COUNT_STEPS)
    used = stack_used(painted, top);
    stack = used > stack ? used : stack;
#endif
    if (code != MK_OK) {
      printf("control step %d failed with code %d\n", k, code);
      return 2;
    }
#ifdef MK_REFERENCE_PATH
    for (wheel = 0; wheel < 2; ++wheel) {
      magnitude = u[wheel] < 0.0f ? -u[wheel] : u[wheel];
      peak_torque = magnitude > peak_torque ? magnitude : peak_torque;
    }
    magnitude = s[4] < 0.0f ? -s[4] : s[4];
    peak_swing = magnitude > peak_swing ? magnitude : peak_swing;
#endif
#ifdef MK_LOGGING
    log_row(log_file, k, u, s);
#endif
    if (plant_step(s, u, SAMPLE_TIME) != 0) {
      printf("plant step %d failed\n", k);
      return 2;
    }
#if defined(MK_CONTROLLER_STATE_SIZE) && !defined(MK_LAW_EXTENDED)
    state.q += SAMPLE_TIME * rate.q; /* Euler, as mk_controller_step_f32 does */
    for (i = 0; i < MK_CONTROLLER_STATE_SIZE - 1; ++i) {
      state.xi[i] += SAMPLE_TIME * rate.xi[i];
    }
#elif !defined(MK_LAW_EXTENDED)
    q += SAMPLE_TIME * qdot;
#endif
  }
  reference((float)STEPS * SAMPLE_TIME, ref);
  error = tracking_error(s, ref);
  if (error > max_error) {
    max_error = error;
  }
#ifdef MK_LOGGING
  if (fclose(log_file) != 0) {
    printf("cannot write the log %s\n", MK_LOG_FILE);
    return 2;
  }
#endif
  format_sci(error, final_text);
  format_sci(max_error, max_text);
  printf("final_error=%s max_error=%s steps=%d\n", final_text, max_text, STEPS);
#ifdef MK_REFERENCE_PATH
  format_sci(peak_torque, torque_text);
  format_sci(peak_swing, swing_text);
  printf("peak_torque=%s peak_swing=%s (the path's reference from mk_reference_f32)\n",
         torque_text, swing_text);
#endif
#if defined(__arm__) && !defined(MK_COUNT_STEPS)
  printf("stack_bytes_per_control_step=%lu (painted; libm included)\n", (unsigned long)stack);
#endif
  return 0;
}
