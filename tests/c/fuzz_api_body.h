/* One precision of fuzz_api.c, included once per precision with T (the C type), S (f64 or
 * f32), U (F64 or F32), TLOG_LO, TLOG_HI (log10 of the smallest and largest magnitudes
 * drawn) and BAND (the config field of the guard's half-width) defined. */
#include <float.h>

#define PASTE2(a, b) a##_##b
#define PASTE(a, b) PASTE2(a, b)
#define FN(name) PASTE(name, S)
#define TMIN_NORMAL (sizeof(T) == sizeof(float) ? (double)FLT_MIN : DBL_MIN)

/* Ordinary ranges of each input's elements. */
static const double FN(S_LO)[8] = {-5, -5, -5, -5, -3.1416, -1.5, -1.5, -1.5};
static const double FN(S_HI)[8] = {5, 5, 5, 5, 3.1416, 1.5, 1.5, 1.5};
static const double FN(GAIN)[6] = {7, 20, 20, 7, 20, 20};

/* A value as an adversary would pick it: a log-uniform magnitude over the whole range, a
 * subnormal, +-0, NaN, +-inf, or an ordinary value in [lo, hi]. */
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

static void FN(fill)(struct rng *r, T *x, int n, const double *lo, const double *hi,
                     double scale_lo, double scale_hi, double p_adversarial)
{
  int adversarial = chance(r, p_adversarial), i;
  for (i = 0; i < n; ++i) {
    double a = lo ? lo[i] : scale_lo, b = hi ? hi[i] : scale_hi;
    x[i] = adversarial ? FN(adversarial)(r, a, b) : (T)uniform(r, a, b);
  }
}

struct FN(inputs) {
  T s[8], q, ref[8], gains[6], eps[2], u[2];
};

static void FN(draw)(const struct config *c, struct rng *r, struct FN(inputs) *in)
{
  double p;
  int i;
  FN(fill)(r, in->s, 8, FN(S_LO), FN(S_HI), 0, 0, 0.2);
  FN(fill)(r, in->ref, 8, NULL, NULL, -1, 1, 0.2);
  FN(fill)(r, in->u, 2, NULL, NULL, -5, 5, 0.2);
  p = uniform(r, 0, 1);
  in->q = p < 0.6 ? (T)uniform(r, -5, 5) : p < 0.7 ? (T)(chance(r, 0.5) ? 0.0 : -0.0)
                                                   : FN(adversarial)(r, -5, 5);
  p = uniform(r, 0, 1);
  for (i = 0; i < 6; ++i) {
    in->gains[i] = (T)(FN(GAIN)[i] * uniform(r, 0.5, 1.5));
    if (p < 0.10) {      /* extreme gains, either sign */
      in->gains[i] = (T)((chance(r, 0.8) ? 1.0 : -1.0) * pow(10.0, uniform(r, TLOG_LO, TLOG_HI)));
    } else if (p < 0.15) {
      in->gains[i] = FN(adversarial)(r, 0, 30);
    }
  }
  p = uniform(r, 0, 1);
  if (p < 0.30) {
    in->eps[0] = in->eps[1] = (T)0;
  } else if (p < 0.60) {
    in->eps[0] = (T)uniform(r, 1e-3, 0.1);
    in->eps[1] = (T)uniform(r, 1e-3, 0.1);
  } else if (p < 0.75) {   /* extreme, both positive (may round to 0 in f32: then invalid) */
    in->eps[0] = (T)pow(10.0, uniform(r, TLOG_LO, TLOG_HI));
    in->eps[1] = (T)pow(10.0, uniform(r, TLOG_LO, TLOG_HI));
  } else if (p < 0.85) {   /* invalid: a negative one, or exactly one zero */
    in->eps[0] = (T)(chance(r, 0.5) ? -uniform(r, 0, 1) : 0.0);
    in->eps[1] = (T)uniform(r, 1e-3, 0.1);
    if (chance(r, 0.5)) {
      T t = in->eps[0];
      in->eps[0] = in->eps[1];
      in->eps[1] = t;
    }
  } else {
    in->eps[0] = FN(adversarial)(r, 0, 0.1);
    in->eps[1] = FN(adversarial)(r, 0, 0.1);
  }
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

/* Every element exactly +0.0. */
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

static void FN(fill_garbage)(T *x, int n)
{
  int i;
  for (i = 0; i < n; ++i) {
    x[i] = (T)12345.0;
  }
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

/* The guard's conditions on a call: code 6 only near a singular angle, and always well
 * inside the band (when nothing else fails first). */
static void FN(check_guard)(struct run *run, int f, long k, int code, T q, T alpha, int first)
{
  double dist = singular_distance(run->config, (double)alpha), band = run->config->BAND;
  int guarded = run->config->guard_any_q || q < 0 || q > 0;
  if (code == MK_ERR_INPUT_MAP_SINGULAR) {
    EXPECT(guarded, "input map refused with q = 0");
    EXPECT(!(dist >= 1.1 * band), "input map refused outside the guard band");
  }
  if (first && guarded && dist < 0.9 * band) {
    EXPECT(code == MK_ERR_INPUT_MAP_SINGULAR, "input map not refused inside the guard band");
  }
}

static void FN(decoupling)(struct run *run, const struct FN(inputs) *in, struct rng *r, long k)
{
  const int f = sizeof(T) == sizeof(double) ? 0 : 3;
  struct FN(inputs) copy = *in;
  T g[2], D[4];
  int code, finite = FN(finite)(in->s, 8) && isfinite(in->q), which;
  uint64_t h = 0xCBF29CE484222325ull;
  FN(fill_garbage)(g, 2);
  FN(fill_garbage)(D, 4);
  code = FN(mk_decoupling)(in->s, in->q, g, D);
  h = fnv1a(fnv1a(h, g, sizeof g), D, sizeof D);
  FN(record)(run, f, k, code, h);
  if (run->check) {
    EXPECT(!memcmp(&copy, in, sizeof copy), "an input was written");
    EXPECT(code == 0 || code == 1 || code == 4 || code == 6, "undocumented code");
    EXPECT((code == MK_ERR_NONFINITE_INPUT) == !finite, "non-finite input misreported");
    EXPECT(code != 0 || (FN(finite)(g, 2) && FN(finite)(D, 4)), "MK_OK with a non-finite output");
    EXPECT(code == 0 || (FN(zero)(g, 2) && FN(zero)(D, 4)), "an error left a nonzero output");
    if (finite) {
      FN(check_guard)(run, f, k, code, in->q, in->s[4], 1);
    }
  }
  which = (int)(next_u64(r) % 3);
  FN(fill_garbage)(g, 2);
  FN(fill_garbage)(D, 4);
  code = FN(mk_decoupling)(which == 0 ? NULL : in->s, in->q, which == 1 ? NULL : g,
                           which == 2 ? NULL : D);
  if (run->check) {
    EXPECT(code == MK_ERR_NULL, "a NULL pointer not reported");
    EXPECT((which == 1 || FN(zero)(g, 2)) && (which == 2 || FN(zero)(D, 4)),
           "a NULL call left a nonzero output");
  }
}

static void FN(control)(struct run *run, const struct FN(inputs) *in, struct rng *r, long k)
{
  const int f = sizeof(T) == sizeof(double) ? 1 : 4;
  struct FN(inputs) copy = *in;
  T u[2], qdot, eta;
  const T *e = in->eps;
  int code, which, eps_valid, singular, finite = FN(finite)(in->s, 8) && isfinite(in->q)
      && FN(finite)(in->ref, 8) && FN(finite)(in->gains, 6) && FN(finite)(in->eps, 2);
  uint64_t h = 0xCBF29CE484222325ull;
  FN(fill_garbage)(u, 2);
  qdot = (T)12345.0;
  code = FN(mk_control)(in->s, in->q, in->ref, in->gains, in->eps, u, &qdot);
  h = fnv1a(fnv1a(h, u, sizeof u), &qdot, sizeof qdot);
  FN(record)(run, f, k, code, h);
  if (run->check) {
    eps_valid = (e[0] > 0 && e[1] > 0) || (e[0] <= 0 && e[0] >= 0 && e[1] <= 0 && e[1] >= 0);
    eta = in->s[5] + in->s[6] + in->s[7];
    singular = eps_valid && !(e[0] > 0) && eta <= PASTE(MK_SINGULAR_TOL, U)
               && eta >= -PASTE(MK_SINGULAR_TOL, U);
    EXPECT(!memcmp(&copy, in, sizeof copy), "an input was written");
    EXPECT(code >= 0 && code <= 6 && code != MK_ERR_NULL, "undocumented code");
    EXPECT((code == MK_ERR_NONFINITE_INPUT) == !finite, "non-finite input misreported");
    EXPECT(code != 0 || (FN(finite)(u, 2) && isfinite(qdot)), "MK_OK with a non-finite output");
    EXPECT(code == 0 || (FN(zero)(u, 2) && FN(zero)(&qdot, 1)), "an error left a nonzero output");
    if (finite) {
      EXPECT((code == MK_ERR_INVALID_EPS) == !eps_valid, "invalid eps misreported");
      EXPECT((code == MK_ERR_SINGULAR) == singular, "singular D misreported");
      FN(check_guard)(run, f, k, code, in->q, in->s[4], eps_valid && !singular);
    }
  }
  which = (int)(next_u64(r) % 6);
  FN(fill_garbage)(u, 2);
  qdot = (T)12345.0;
  code = FN(mk_control)(which == 0 ? NULL : in->s, in->q, which == 1 ? NULL : in->ref,
                        which == 2 ? NULL : in->gains, which == 3 ? NULL : in->eps,
                        which == 4 ? NULL : u, which == 5 ? NULL : &qdot);
  if (run->check) {
    EXPECT(code == MK_ERR_NULL, "a NULL pointer not reported");
    EXPECT((which == 4 || FN(zero)(u, 2)) && (which == 5 || FN(zero)(&qdot, 1)),
           "a NULL call left a nonzero output");
  }
}

static void FN(dynamics)(struct run *run, const struct FN(inputs) *in, struct rng *r, long k)
{
  const int f = sizeof(T) == sizeof(double) ? 2 : 5;
  struct FN(inputs) copy = *in;
  T sdot[8];
  int code, which, finite = FN(finite)(in->s, 8) && FN(finite)(in->u, 2);
  uint64_t h = 0xCBF29CE484222325ull;
  FN(fill_garbage)(sdot, 8);
  code = FN(mk_dynamics)(in->s, in->u, sdot);
  h = fnv1a(h, sdot, sizeof sdot);
  FN(record)(run, f, k, code, h);
  if (run->check) {
    EXPECT(!memcmp(&copy, in, sizeof copy), "an input was written");
    EXPECT(code == 0 || code == 1 || code == 4, "undocumented code");
    EXPECT((code == MK_ERR_NONFINITE_INPUT) == !finite, "non-finite input misreported");
    EXPECT(code != 0 || FN(finite)(sdot, 8), "MK_OK with a non-finite output");
    EXPECT(code == 0 || FN(zero)(sdot, 8), "an error left a nonzero output");
  }
  which = (int)(next_u64(r) % 3);
  FN(fill_garbage)(sdot, 8);
  code = FN(mk_dynamics)(which == 0 ? NULL : in->s, which == 1 ? NULL : in->u,
                         which == 2 ? NULL : sdot);
  if (run->check) {
    EXPECT(code == MK_ERR_NULL, "a NULL pointer not reported");
    EXPECT(which == 2 || FN(zero)(sdot, 8), "a NULL call left a nonzero output");
  }
}

static void FN(run)(struct run *run, struct rng *r)
{
  struct FN(inputs) in;
  long k;
  for (k = 0; k < run->config->calls; ++k) {
    FN(draw)(run->config, r, &in);
    FN(decoupling)(run, &in, r, k);
    FN(control)(run, &in, r, k);
    FN(dynamics)(run, &in, r, k);
  }
}

#undef EXPECT
#undef TMIN_NORMAL
#undef FN
#undef PASTE
#undef PASTE2
