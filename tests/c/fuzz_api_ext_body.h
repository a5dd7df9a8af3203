/* One precision of fuzz_api_ext.c, included once per precision with T (the C type), S (f64
 * or f32), U (F64 or F32), TLOG_LO, TLOG_HI (log10 of the smallest and largest magnitudes
 * drawn), BAND (the config field of the guard's half-width) and TBIG (the largest T). */
#include <float.h>

#define PASTE2(a, b) a##_##b
#define PASTE(a, b) PASTE2(a, b)
#define FN(name) PASTE(name, S)
#define STATE PASTE(mk_ext_state, S)
#define CONFIG PASTE(mk_ext_config, S)
#define N_STATE ((int)(sizeof(STATE) / sizeof(T)))
#define TMIN_NORMAL (sizeof(T) == sizeof(float) ? (double)FLT_MIN : DBL_MIN)

static const double FN(S_LO)[8] = {-5, -5, -5, -5, -3.1416, -1.5, -1.5, -1.5};
static const double FN(S_HI)[8] = {5, 5, 5, 5, 3.1416, 1.5, 1.5, 1.5};
/* q, z, p, a, d, last jerk, last held jerk */
/* The state's ranges; an output with states of its own (the body point's point[2], after the
 * axle's 13) in [-5, 5] m. */
static const double FN(X_LO)[15] = {-5, -1, -1, -1.5, -1.5, -5, -5, -10, -10, -5, -5, -5, -5,
                                    -5, -5};
static const double FN(X_HI)[15] = {5, 1, 1, 1.5, 1.5, 5, 5, 10, 10, 5, 5, 5, 5, 5, 5};
static const double FN(GAIN)[8] = {3.62, 17.35, 30.35, 20.52, 3.62, 17.35, 30.35, 20.52};

static T FN(adversarial)(struct rng *r, double lo, double hi)
{
  double p = uniform(r, 0, 1), sign = chance(r, 0.5) ? -1.0 : 1.0;
  if (p < 0.40) {
    return (T)(sign * pow(10.0, uniform(r, TLOG_LO, TLOG_HI)));
  }
  if (p < 0.50) {
    return (T)(sign * uniform(r, 0, 1) * TMIN_NORMAL);
  }
  if (p < 0.60) {
    return (T)(sign * 0.0);
  }
  if (p < 0.65) {
    return sign > 0 ? (T)NAN : -(T)NAN;
  }
  if (p < 0.70) {
    return (T)(sign * INFINITY);
  }
  return (T)uniform(r, lo, hi);
}

/* n values in [lo_i, hi_i]; with probability p one of them, at a random position, adversarial. */
static void FN(fill)(struct rng *r, T *x, int n, const double *lo, const double *hi, double p)
{
  int i;
  for (i = 0; i < n; ++i) {
    x[i] = (T)uniform(r, lo[i], hi[i]);
  }
  if (chance(r, p)) {
    i = (int)(next_u64(r) % (uint64_t)n);
    x[i] = FN(adversarial)(r, lo[i], hi[i]);
  }
}

struct FN(inputs) {
  T s[8], q0, ref[8], ts;
  STATE state;
  CONFIG config;
};

static void FN(draw)(const struct config *c, struct rng *r, struct FN(inputs) *in)
{
  static const double ref_lo[8] = {-1, -1, -1, -1, -1, -1, -1, -1};
  static const double ref_hi[8] = {1, 1, 1, 1, 1, 1, 1, 1};
  T x[N_STATE];
  double p;
  int i;
  memset(in, 0, sizeof *in);
  FN(fill)(r, in->s, 8, FN(S_LO), FN(S_HI), 0.15);
  FN(fill)(r, in->ref, 8, ref_lo, ref_hi, 0.1);
  FN(fill)(r, x, N_STATE, FN(X_LO), FN(X_HI), 0.15);
  if (chance(r, 0.1)) {
    x[0] = (T)(chance(r, 0.5) ? 0.0 : -0.0);
  }
  memcpy(&in->state, x, sizeof x);
  in->q0 = chance(r, 0.8) ? (T)uniform(r, -5, 5) : FN(adversarial)(r, -5, 5);
  p = uniform(r, 0, 1);
  for (i = 0; i < 8; ++i) {
    in->config.gains[i] = (T)(FN(GAIN)[i] * uniform(r, 0.5, 1.5));
    if (p < 0.10) {
      in->config.gains[i] = (T)((chance(r, 0.8) ? 1.0 : -1.0) *
                                pow(10.0, uniform(r, TLOG_LO, TLOG_HI)));
    } else if (p < 0.15) {
      in->config.gains[i] = FN(adversarial)(r, 0, 30);
    }
  }
  if (chance(r, 0.3)) {   /* no integral action */
    in->config.gains[0] = in->config.gains[4] = (T)0;
  }
  p = uniform(r, 0, 1);
  if (p < 0.30) {
    in->config.eps[0] = in->config.eps[1] = (T)0;
  } else if (p < 0.60) {
    in->config.eps[0] = (T)uniform(r, 1e-3, 0.1);
    in->config.eps[1] = (T)uniform(r, 1e-3, 0.1);
  } else if (p < 0.75) {
    in->config.eps[0] = (T)pow(10.0, uniform(r, TLOG_LO, TLOG_HI));
    in->config.eps[1] = (T)pow(10.0, uniform(r, TLOG_LO, TLOG_HI));
  } else if (p < 0.85) {   /* invalid: a negative one, or exactly one zero */
    in->config.eps[0] = (T)(chance(r, 0.5) ? -uniform(r, 0, 1) : 0.0);
    in->config.eps[1] = (T)uniform(r, 1e-3, 0.1);
    if (chance(r, 0.5)) {
      T t = in->config.eps[0];
      in->config.eps[0] = in->config.eps[1];
      in->config.eps[1] = t;
    }
  } else {
    in->config.eps[0] = FN(adversarial)(r, 0, 0.1);
    in->config.eps[1] = FN(adversarial)(r, 0, 0.1);
  }
  for (i = 0; i < 2; ++i) {
    p = uniform(r, 0, 1);
    in->config.observer_bandwidth[i] = p < 0.3 ? (T)0 : p < 0.8 ? (T)uniform(r, 1, 200)
                                                                : FN(adversarial)(r, 0, 1e4);
  }
  p = uniform(r, 0, 1);
  in->config.torque_limit = p < 0.5 ? (T)TBIG : p < 0.8 ? (T)uniform(r, 0.5, 10)
                                                        : FN(adversarial)(r, 0, 100);
  in->config.antiwindup_residual = chance(r, 0.85) ? (T)uniform(r, 0, 1)
                                                   : FN(adversarial)(r, 0, 10);
  p = uniform(r, 0, 1);
  in->config.one_sample_delay = p < 0.4 ? (T)0 : p < 0.8 ? (T)1 : FN(adversarial)(r, -1, 2);
  p = uniform(r, 0, 1);
  in->ts = p < 0.5 ? (T)uniform(r, 0, 0.05) : p < 0.6 ? (T)0 : p < 0.7 ? (T)-uniform(r, 0, 1)
                                                                      : FN(adversarial)(r, 0, 1);
  if (chance(r, 0.15)) {   /* eta123 within 1e-12 of zero */
    in->s[7] = -(in->s[5] + in->s[6]) + (T)uniform(r, -1e-12, 1e-12);
  }
  p = uniform(r, 0, 1);
  if (c->n_angles && p < 0.25) {   /* alpha at a singular angle (+ 2 pi k) */
    double at = c->angles[next_u64(r) % (uint64_t)c->n_angles]
                + 2 * 3.141592653589793 * (double)((int)(next_u64(r) % 5) - 2) * (p < 0.05);
    in->s[4] = (T)(at + (p < 0.15 ? uniform(r, -1e-12, 1e-12)
                                  : uniform(r, -2 * c->BAND, 2 * c->BAND)));
  }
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
    if (!(x[i] == 0) || signbit(x[i])) {
      return 0;
    }
  }
  return 1;
}

static int FN(state_finite)(const STATE *st)
{
  T x[N_STATE];
  memcpy(x, st, sizeof x);
  return FN(finite)(x, N_STATE);
}

static int FN(state_zero)(const STATE *st)
{
  T x[N_STATE];
  memcpy(x, st, sizeof x);
  return FN(zero)(x, N_STATE);
}

static void FN(garbage)(STATE *st)
{
  T x[N_STATE];
  int i;
  for (i = 0; i < N_STATE; ++i) {
    x[i] = (T)12345.0;
  }
  memcpy(st, x, sizeof x);
}

/* Every real input of a step or rate call is finite. */
static int FN(inputs_finite)(const struct FN(inputs) *in)
{
  const CONFIG *c = &in->config;
  return FN(finite)(in->s, 8) && FN(state_finite)(&in->state) && FN(finite)(in->ref, 8)
         && FN(finite)(c->gains, 8) && FN(finite)(c->eps, 2)
         && FN(finite)(c->observer_bandwidth, 2) && isfinite(c->torque_limit)
         && isfinite(c->antiwindup_residual) && isfinite(c->one_sample_delay);
}

static void FN(violation)(struct run *run, int f, long k, int code, const char *what)
{
  if (run->check && run->violations < 20) {
    fprintf(stderr, "violation: %s call %ld returned %d: %s\n", FUNCTION_NAMES[f], k, code, what);
  }
  run->violations += run->check;
}

#define EXPECT(cond, what) \
  do { \
    if (!(cond)) { \
      FN(violation)(run, f, k, code, what); \
    } \
  } while (0)

static void FN(record)(struct run *run, int f, long k, int code, uint64_t h)
{
  run->hashes[(long)f * run->config->calls + k] = fnv1a(h, &code, sizeof code);
  if (code >= 0 && code < 8) {
    run->codes[f][code] += run->check;
  }
}

/* The conditions of the law's codes 3, 2 and 6 on a call with finite inputs. */
static void FN(check_law)(struct run *run, int f, long k, int code, const struct FN(inputs) *in)
{
  const T *e = in->config.eps;
  T eta = in->s[5] + in->s[6] + in->s[7], q = in->state.q;
  int eps_valid = (e[0] > 0 && e[1] > 0) || (e[0] <= 0 && e[0] >= 0 && e[1] <= 0 && e[1] >= 0);
#ifdef MK_CONTROLLER_STATE_SIZE
  /* the body point's det D is its own (sig - kappa rho alpha): only the law is checked */
  int singular = eps_valid && !(e[0] > 0) && code == MK_ERR_SINGULAR;
  (void)eta;
#else
  int singular = eps_valid && !(e[0] > 0) && eta <= PASTE(MK_SINGULAR_TOL, U)
                 && eta >= -PASTE(MK_SINGULAR_TOL, U);
#endif
  double dist = singular_distance(run->config, (double)in->s[4]), band = run->config->BAND;
  int q_nonzero = q < 0 || q > 0;
  EXPECT((code == MK_ERR_INVALID_EPS) == !eps_valid, "invalid eps misreported");
  EXPECT((code == MK_ERR_SINGULAR) == singular, "singular D misreported");
  if (code == MK_ERR_INPUT_MAP_SINGULAR) {
    EXPECT(q_nonzero, "input map refused with q = 0");
    EXPECT(!(dist >= 1.1 * band), "input map refused outside the guard band");
  }
  if (eps_valid && !singular && q_nonzero && dist < 0.9 * band) {
    EXPECT(code == MK_ERR_INPUT_MAP_SINGULAR, "input map not refused inside the guard band");
  }
}

static void FN(init)(struct run *run, const struct FN(inputs) *in, struct rng *r, long k)
{
  const int f = sizeof(T) == sizeof(double) ? 0 : 3;
  struct FN(inputs) copy = *in;
  STATE st;
  int code, finite = FN(finite)(in->s, 8) && isfinite(in->q0);
  FN(garbage)(&st);
  code = FN(mk_ext_init)(&st, in->s, in->q0);
  FN(record)(run, f, k, code, fnv1a(0xCBF29CE484222325ull, &st, sizeof st));
  if (run->check) {
    EXPECT(!memcmp(&copy, in, sizeof copy), "an input was written");
    EXPECT(code == 0 || code == 1 || code == 4, "undocumented code");
    EXPECT((code == MK_ERR_NONFINITE_INPUT) == !finite, "non-finite input misreported");
    EXPECT(code != 0 || FN(state_finite)(&st), "MK_OK with a non-finite state");
    EXPECT(code == 0 || FN(state_zero)(&st), "an error left a nonzero state");
  }
  FN(garbage)(&st);
  if (next_u64(r) % 2) {
    code = FN(mk_ext_init)(&st, NULL, in->q0);
    if (run->check) {
      EXPECT(code == MK_ERR_NULL && FN(state_zero)(&st), "a NULL pointer not reported");
    }
  } else {
    code = FN(mk_ext_init)(NULL, in->s, in->q0);
    if (run->check) {
      EXPECT(code == MK_ERR_NULL, "a NULL pointer not reported");
    }
  }
}

static void FN(step)(struct run *run, const struct FN(inputs) *in, struct rng *r, long k)
{
  const int f = sizeof(T) == sizeof(double) ? 1 : 4;
  struct FN(inputs) copy = *in;
  STATE st = in->state;
  T u[2] = {(T)12345.0, (T)12345.0};
  int code, which, finite = FN(inputs_finite)(in) && isfinite(in->ts);
  uint64_t h;
  code = FN(mk_ext_step)(&st, in->s, in->ref, &in->config, in->ts, u);
  h = fnv1a(fnv1a(0xCBF29CE484222325ull, u, sizeof u), &st, sizeof st);
  FN(record)(run, f, k, code, h);
  if (run->check) {
    EXPECT(!memcmp(&copy, in, sizeof copy), "an input was written");
    EXPECT(code >= 0 && code <= 6 && code != MK_ERR_NULL, "undocumented code");
    EXPECT((code == MK_ERR_NONFINITE_INPUT) == !finite, "non-finite input misreported");
    EXPECT(code != 0 || (FN(finite)(u, 2) && FN(state_finite)(&st)),
           "MK_OK with a non-finite output");
    EXPECT(code == 0 || FN(zero)(u, 2), "an error left a nonzero output");
    EXPECT(code == 0 || !memcmp(&st, &in->state, sizeof st), "an error changed the state");
    EXPECT(!(in->ts <= 0) || !memcmp(&st, &in->state, sizeof st), "ts <= 0 changed the state");
    if (finite) {
      FN(check_law)(run, f, k, code, in);
    }
  }
  which = (int)(next_u64(r) % 5);
  st = in->state;
  u[0] = u[1] = (T)12345.0;
  code = FN(mk_ext_step)(which == 0 ? NULL : &st, which == 1 ? NULL : in->s,
                         which == 2 ? NULL : in->ref, which == 3 ? NULL : &in->config, in->ts,
                         which == 4 ? NULL : u);
  if (run->check) {
    EXPECT(code == MK_ERR_NULL, "a NULL pointer not reported");
    EXPECT(which == 4 || FN(zero)(u, 2), "a NULL call left a nonzero output");
    EXPECT(!memcmp(&st, &in->state, sizeof st), "a NULL call changed the state");
  }
}

static void FN(rate)(struct run *run, const struct FN(inputs) *in, struct rng *r, long k)
{
  const int f = sizeof(T) == sizeof(double) ? 2 : 5;
  struct FN(inputs) copy = *in;
  STATE dx;
  T u[2] = {(T)12345.0, (T)12345.0};
  int code, which, finite = FN(inputs_finite)(in);
  uint64_t h;
  FN(garbage)(&dx);
  code = FN(mk_ext_rate)(&in->state, in->s, in->ref, &in->config, u, &dx);
  h = fnv1a(fnv1a(0xCBF29CE484222325ull, u, sizeof u), &dx, sizeof dx);
  FN(record)(run, f, k, code, h);
  if (run->check) {
    EXPECT(!memcmp(&copy, in, sizeof copy), "an input was written");
    EXPECT(code >= 0 && code <= 6 && code != MK_ERR_NULL, "undocumented code");
    EXPECT((code == MK_ERR_NONFINITE_INPUT) == !finite, "non-finite input misreported");
    EXPECT(code != 0 || (FN(finite)(u, 2) && FN(state_finite)(&dx)),
           "MK_OK with a non-finite output");
    EXPECT(code == 0 || (FN(zero)(u, 2) && FN(state_zero)(&dx)),
           "an error left a nonzero output");
    if (finite) {
      FN(check_law)(run, f, k, code, in);
    }
  }
  which = (int)(next_u64(r) % 6);
  FN(garbage)(&dx);
  u[0] = u[1] = (T)12345.0;
  code = FN(mk_ext_rate)(which == 0 ? NULL : &in->state, which == 1 ? NULL : in->s,
                         which == 2 ? NULL : in->ref, which == 3 ? NULL : &in->config,
                         which == 4 ? NULL : u, which == 5 ? NULL : &dx);
  if (run->check) {
    EXPECT(code == MK_ERR_NULL, "a NULL pointer not reported");
    EXPECT((which == 4 || FN(zero)(u, 2)) && (which == 5 || FN(state_zero)(&dx)),
           "a NULL call left a nonzero output");
  }
}

static void FN(run)(struct run *run, struct rng *r)
{
  struct FN(inputs) in;
  long k;
  for (k = 0; k < run->config->calls; ++k) {
    FN(draw)(run->config, r, &in);
    FN(init)(run, &in, r, k);
    FN(step)(run, &in, r, k);
    FN(rate)(run, &in, r, k);
  }
}

#undef PASTE2
#undef PASTE
#undef FN
#undef STATE
#undef CONFIG
#undef N_STATE
#undef TMIN_NORMAL
#undef EXPECT
