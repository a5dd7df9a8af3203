/* One precision of fuzz_state.c, included with T (the C type), S (f64 or f32), TLOG_LO,
 * TLOG_HI (log10 of the smallest and largest magnitudes drawn) and FIRST (the index of its
 * first function in FUNCTION_NAMES) defined. */
#include <float.h>

#define PASTE2(a, b) a##_##b
#define PASTE(a, b) PASTE2(a, b)
#define FN(name) PASTE(name, S)
#define STATE PASTE(mk_controller_state, S)
#define TMIN_NORMAL (sizeof(T) == sizeof(float) ? (double)FLT_MIN : DBL_MIN)

static T FN(value)(struct rng *r, double lo, double hi, double p_adversarial)
{
  double p, sign;
  if (!chance(r, p_adversarial)) {
    return (T)uniform(r, lo, hi);
  }
  p = uniform(r, 0, 1);
  sign = chance(r, 0.5) ? -1.0 : 1.0;
  if (p < 0.45) {
    return (T)(sign * pow(10.0, uniform(r, TLOG_LO, TLOG_HI)));
  }
  if (p < 0.55) {
    return (T)(sign * uniform(r, 0, 1) * TMIN_NORMAL);
  }
  if (p < 0.70) {
    return (T)(sign * 0.0);
  }
  if (p < 0.85) {
    return sign > 0 ? (T)NAN : -(T)NAN;
  }
  return (T)(sign * INFINITY);
}

static int FN(finite)(const T *x, int n)
{
  int i;
  for (i = 0; i < n; ++i) {
    if (!isfinite(x[i])) {
      return 0;
    }
  }
  return 1;
}

static int FN(zero)(const T *x, int n)
{
  int i;
  for (i = 0; i < n; ++i) {
    if (!(x[i] == (T)0) || signbit(x[i])) {
      return 0;
    }
  }
  return 1;
}

/* The code's claims that depend on the inputs: 1 when the code contradicts them. */
static int FN(wrong)(int code, int any_null, int nonfinite, int eps_valid)
{
  if (code < MK_OK || code > MK_ERR_INPUT_MAP_SINGULAR) {
    return 1;
  }
  if ((code == MK_ERR_NULL) != any_null) {
    return 1;
  }
  if (!any_null && ((code == MK_ERR_NONFINITE_INPUT) != nonfinite)) {
    return 1;
  }
  if (code == MK_ERR_INVALID_EPS && (nonfinite || eps_valid)) {
    return 1;
  }
  return 0;
}

static void FN(once)(struct rng *r)
{
  T s[8], ref[8], gains[6], eps[2], u[2], g[2], D[4], sdot[8], ts, q0;
  T s_copy[8], ref_copy[8], gains_copy[6], eps_copy[2];
  STATE state, before, rate;
  int i, code, null_slot = chance(r, 0.125) ? (int)uniform(r, 0, 7) : -1;
  int eps_valid, nonfinite_s, nonfinite_state, nonfinite_law;
  static const double lo[8] = {-5, -5, -5, -5, -1, -1.5, -1.5, -1.5};
  static const double hi[8] = {5, 5, 5, 5, 1, 1.5, 1.5, 1.5};
  double p_adv = chance(r, 0.3) ? 0.2 : 0.0;
  for (i = 0; i < 8; ++i) {
    s[i] = FN(value)(r, lo[i], hi[i], p_adv);
    ref[i] = FN(value)(r, -1, 1, p_adv);
  }
  if (chance(r, 0.1)) { /* at rest, alpha = 0: det D = 0 */
    s[4] = s[5] = s[6] = s[7] = (T)0;
  }
  for (i = 0; i < 6; ++i) {
    gains[i] = FN(value)(r, 1, 50, p_adv);
  }
  code = (int)uniform(r, 0, 4);
  eps[0] = eps[1] = (T)0.01;
  if (code == 1) {
    eps[0] = eps[1] = (T)0;
  } else if (code == 2) {
    eps[0] = FN(value)(r, -1, 1, 0.5);
    eps[1] = FN(value)(r, -1, 1, 0.5);
  }
  ts = FN(value)(r, -0.01, 0.01, p_adv);
  q0 = FN(value)(r, -5, 5, p_adv);
  state.q = FN(value)(r, -5, 5, p_adv);
  for (i = 0; i < MK_CONTROLLER_STATE_SIZE - 1; ++i) {
    state.xi[i] = (T)(s[i] + FN(value)(r, -0.1, 0.1, p_adv));
  }
  eps_valid = ((eps[0] > (T)0 && eps[1] > (T)0) || (eps[0] == (T)0 && eps[1] == (T)0));
  nonfinite_s = !FN(finite)(s, 8);
  nonfinite_state = !(isfinite(state.q) && FN(finite)(state.xi, MK_CONTROLLER_STATE_SIZE - 1));
  nonfinite_law = nonfinite_s || nonfinite_state || !FN(finite)(ref, 8) || !FN(finite)(gains, 6)
                  || !FN(finite)(eps, 2);
  memcpy(s_copy, s, sizeof s);
  memcpy(ref_copy, ref, sizeof ref);
  memcpy(gains_copy, gains, sizeof gains);
  memcpy(eps_copy, eps, sizeof eps);

  /* init */
  code = FN(mk_controller_init)(null_slot == 0 ? NULL : &state, null_slot == 1 ? NULL : s, q0);
  tally(FIRST, code);
  if (null_slot != 0) {
    if (FN(wrong)(code, null_slot == 1, nonfinite_s || !isfinite(q0), 1)) {
      fail(FUNCTION_NAMES[FIRST], "wrong code", code);
    }
    if (code != MK_OK && !(FN(zero)(&state.q, 1) && FN(zero)(state.xi, MK_CONTROLLER_STATE_SIZE - 1))) {
      fail(FUNCTION_NAMES[FIRST], "state not zeroed on an error", code);
    }
    if (code == MK_OK && !(isfinite(state.q) && FN(finite)(state.xi, MK_CONTROLLER_STATE_SIZE - 1))) {
      fail(FUNCTION_NAMES[FIRST], "non-finite state on MK_OK", code);
    }
  }
  if (code != MK_OK || chance(r, 0.3)) { /* an adversarial state again */
    state.q = FN(value)(r, -5, 5, p_adv);
    for (i = 0; i < MK_CONTROLLER_STATE_SIZE - 1; ++i) {
      state.xi[i] = FN(value)(r, -5, 5, p_adv);
    }
  }
  nonfinite_state = !(isfinite(state.q) && FN(finite)(state.xi, MK_CONTROLLER_STATE_SIZE - 1));
  nonfinite_law = nonfinite_s || nonfinite_state || !FN(finite)(ref, 8) || !FN(finite)(gains, 6)
                  || !FN(finite)(eps, 2);
  before = state;

  /* decoupling */
  code = FN(mk_controller_decoupling)(null_slot == 2 ? NULL : &state, s, g, null_slot == 3 ? NULL : D);
  tally(FIRST + 1, code);
  if (FN(wrong)(code, null_slot == 2 || null_slot == 3, nonfinite_s || nonfinite_state, 1)) {
    fail(FUNCTION_NAMES[FIRST + 1], "wrong code", code);
  }
  if (code != MK_OK && !(FN(zero)(g, 2) && (null_slot == 3 || FN(zero)(D, 4)))) {
    fail(FUNCTION_NAMES[FIRST + 1], "outputs not zero on an error", code);
  }
  if (code == MK_OK && !(FN(finite)(g, 2) && FN(finite)(D, 4))) {
    fail(FUNCTION_NAMES[FIRST + 1], "non-finite output on MK_OK", code);
  }

  /* rate */
  code = FN(mk_controller_rate)(&state, s, null_slot == 4 ? NULL : ref, gains, eps, u,
                                null_slot == 5 ? NULL : &rate);
  tally(FIRST + 2, code);
  if (FN(wrong)(code, null_slot == 4 || null_slot == 5, nonfinite_law, eps_valid)) {
    fail(FUNCTION_NAMES[FIRST + 2], "wrong code", code);
  }
  if (code != MK_OK && !(FN(zero)(u, 2) && (null_slot == 5 || (FN(zero)(&rate.q, 1)
                         && FN(zero)(rate.xi, MK_CONTROLLER_STATE_SIZE - 1))))) {
    fail(FUNCTION_NAMES[FIRST + 2], "outputs not zero on an error", code);
  }
  if (code == MK_OK && !(FN(finite)(u, 2) && isfinite(rate.q)
                         && FN(finite)(rate.xi, MK_CONTROLLER_STATE_SIZE - 1))) {
    fail(FUNCTION_NAMES[FIRST + 2], "non-finite output on MK_OK", code);
  }

  /* step */
  code = FN(mk_controller_step)(&state, s, ref, gains, eps, ts, null_slot == 6 ? NULL : u);
  tally(FIRST + 3, code);
  if (FN(wrong)(code, null_slot == 6, nonfinite_law || !isfinite(ts), eps_valid)) {
    fail(FUNCTION_NAMES[FIRST + 3], "wrong code", code);
  }
  if (code != MK_OK && memcmp(&state, &before, sizeof state) != 0) {
    fail(FUNCTION_NAMES[FIRST + 3], "state changed on an error", code);
  }
  if (code != MK_OK && null_slot != 6 && !FN(zero)(u, 2)) {
    fail(FUNCTION_NAMES[FIRST + 3], "torque not zero on an error", code);
  }
  if (code == MK_OK && !(ts > (T)0) && memcmp(&state, &before, sizeof state) != 0) {
    fail(FUNCTION_NAMES[FIRST + 3], "ts <= 0 changed the state", code);
  }
  if (code == MK_OK && !(isfinite(state.q) && FN(finite)(state.xi, MK_CONTROLLER_STATE_SIZE - 1))) {
    fail(FUNCTION_NAMES[FIRST + 3], "non-finite state on MK_OK", code);
  }

  /* dynamics */
  code = FN(mk_dynamics)(s, u, null_slot == 7 ? NULL : sdot);
  tally(FIRST + 4, code);
  if (code < MK_OK || code > MK_ERR_INPUT_MAP_SINGULAR || ((code == MK_ERR_NULL) != (null_slot == 7))) {
    fail(FUNCTION_NAMES[FIRST + 4], "wrong code", code);
  }
  if (code != MK_OK && null_slot != 7 && !FN(zero)(sdot, 8)) {
    fail(FUNCTION_NAMES[FIRST + 4], "outputs not zero on an error", code);
  }

  if (memcmp(s, s_copy, sizeof s) || memcmp(ref, ref_copy, sizeof ref)
      || memcmp(gains, gains_copy, sizeof gains) || memcmp(eps, eps_copy, sizeof eps)) {
    fail("inputs", "an input was written", 0);
  }
}

#undef PASTE2
#undef PASTE
#undef FN
#undef STATE
#undef TMIN_NORMAL
