/* One precision of fuzz_api_est.c: included with T (the real type), S (f32 or f64), TLOG_LO
 * and TLOG_HI (log10 of the smallest subnormal and the largest finite value) defined. */
#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)
#define EST_STATE CAT(mk_est_state_, S)
#define EST_CONFIG CAT(mk_est_config_, S)

/* An adversary's value: mostly moderate, else log-uniform over the whole range, +-0, a
 * subnormal, NaN or +-inf. */
static T CAT(value_, S)(struct rng *r, double scale, int *nonfinite)
{
  double p = uniform(r, 0, 1);
  double sign = chance(r, 0.5) ? -1.0 : 1.0;
  if (p < 0.80) {
    return (T)(sign * scale * uniform(r, 0, 1));
  }
  if (p < 0.93) {
    return (T)(sign * pow(10.0, uniform(r, TLOG_LO, TLOG_HI)));
  }
  if (p < 0.96) {
    return (T)(sign * 0.0);
  }
  if (p < 0.98) {
    *nonfinite = 1;
    return (T)NAN;
  }
  *nonfinite = 1;
  return (T)(sign * INFINITY);
}

static void CAT(fill_, S)(struct rng *r, T *x, int n, double scale, double p_wild, int *nonfinite)
{
  int i;
  for (i = 0; i < n; ++i) {
    if (chance(r, p_wild)) {
      x[i] = CAT(value_, S)(r, scale, nonfinite);
    } else {
      x[i] = (T)(scale * uniform(r, -1, 1));
    }
  }
}

static int CAT(all_finite_, S)(const T *x, int n)
{
  int i;
  for (i = 0; i < n; ++i) {
    if (!isfinite(x[i])) {
      return 0;
    }
  }
  return 1;
}

static int CAT(all_zero_, S)(const T *x, int n)
{
  int i;
  for (i = 0; i < n; ++i) {
    if (x[i] != (T)0) {
      return 0;
    }
  }
  return 1;
}

static void CAT(check_, S)(struct run *run, int function, int code, int documented_mask,
                          int want_null, int want_nonfinite, int want_config)
{
  int want = want_null ? MK_ERR_NULL : want_nonfinite ? MK_ERR_NONFINITE_INPUT
           : want_config ? MK_ERR_INVALID_CONFIG : -1;
  if (code >= 0 && code < 8) {
    run->codes[function][code] += 1;
  }
  if (!(code >= 0 && code < 8 && ((documented_mask >> code) & 1))) {
    violation(run, 1);
  } else if (want >= 0 && code != want) {
    if (getenv("FUZZ_EST_VERBOSE") != NULL) {
      fprintf(stderr, "function %d code %d want %d (null %d nonfinite %d config %d)\n",
              function, code, want, want_null, want_nonfinite, want_config);
    }
    violation(run, 2);
  } else if (want < 0 && code != MK_OK && code != MK_ERR_NONFINITE_OUTPUT) {
    violation(run, 3);
  }
}

static void CAT(run_, S)(struct run *run, struct rng *r, int base)
{
  long k;
  const int documented = (1 << MK_OK) | (1 << MK_ERR_NONFINITE_INPUT)
                         | (1 << MK_ERR_NONFINITE_OUTPUT) | (1 << MK_ERR_NULL)
                         | (1 << MK_ERR_INVALID_CONFIG);
  for (k = 0; k < run->config->calls; ++k) {
    EST_CONFIG config, config_copy;
    EST_STATE state, before;
    T pose[2], counts[2], gyro[3], acc[3], u[2], s[8], ahead[8], ts = (T)0;
    T in_copy[2 + 2 + 3 + 3 + 2 + 8 + 1];
    T out_s[8], out_gyro[3], out_acc[3];
    int bad_config = 0, bad_state = 0, bad_in = 0, bad_cpt = 0, code, which;
    int null_arg = chance(r, 0.05) ? (int)(next_u64(r) % 8) + 1 : 0;
    uint64_t h = 0xcbf29ce484222325ull;
    double p_wild = chance(r, 0.7) ? 0.0 : 0.05;

    CAT(fill_, S)(r, &config.gains[0][0], 72, 0.5, p_wild * 0.2, &bad_config);
    config.counts_per_turn = (T)(chance(r, 0.9) ? uniform(r, 16, 8192) : uniform(r, -10, 10));
    if (chance(r, p_wild)) {
      config.counts_per_turn = CAT(value_, S)(r, 4096, &bad_config);
    }
    bad_cpt = isfinite(config.counts_per_turn) && !(config.counts_per_turn > (T)0);
    CAT(fill_, S)(r, config.imu_position, 3, 0.3, p_wild, &bad_config);
    CAT(fill_, S)(r, state.s, 8, 3.0, p_wild, &bad_state);
    CAT(fill_, S)(r, state.gyro_bias, 3, 0.05, p_wild, &bad_state);
    CAT(fill_, S)(r, pose, 2, 2.0, p_wild, &bad_in);
    CAT(fill_, S)(r, counts, 2, 1e4, p_wild, &bad_in);
    CAT(fill_, S)(r, gyro, 3, 3.0, p_wild, &bad_in);
    CAT(fill_, S)(r, acc, 3, 12.0, p_wild, &bad_in);
    CAT(fill_, S)(r, u, 2, 5.0, p_wild, &bad_in);
    CAT(fill_, S)(r, s, 8, 3.0, p_wild, &bad_in);
    ts = chance(r, 0.1) ? (T)0 : (T)uniform(r, 1e-4, 0.05);
    if (chance(r, p_wild)) {
      ts = CAT(value_, S)(r, 0.05, &bad_in);
    }
    memcpy(&config_copy, &config, sizeof config);
    memcpy(in_copy, pose, sizeof pose);
    memcpy(in_copy + 2, counts, sizeof counts);
    memcpy(in_copy + 4, gyro, sizeof gyro);
    memcpy(in_copy + 7, acc, sizeof acc);
    memcpy(in_copy + 10, u, sizeof u);
    memcpy(in_copy + 12, s, sizeof s);
    in_copy[20] = ts;
    memcpy(&before, &state, sizeof state);

    which = (int)(k % 4);
    if (which == 0) {          /* mk_est_init: reads pose, counts, acc, config */
      int nonfinite = bad_config || !CAT(all_finite_, S)(pose, 2)
                      || !CAT(all_finite_, S)(counts, 2) || !CAT(all_finite_, S)(acc, 3);
      int null = null_arg == 1 || null_arg == 2 || null_arg == 3 || null_arg == 4
                 || null_arg == 5;
      code = CAT(mk_est_init_, S)(null_arg == 1 ? NULL : &state, null_arg == 2 ? NULL : pose,
                                  null_arg == 3 ? NULL : counts, null_arg == 4 ? NULL : acc,
                                  null_arg == 5 ? NULL : &config);
      CAT(check_, S)(run, base + 0, code, documented, null, nonfinite, bad_cpt);
      if (code != MK_OK && null_arg != 1) {
        if (!CAT(all_zero_, S)(state.s, 8) || !CAT(all_zero_, S)(state.gyro_bias, 3)) {
          violation(run, 4);             /* zeroed on an error */
        }
      } else if (code == MK_OK && !(CAT(all_finite_, S)(state.s, 8)
                                    && CAT(all_finite_, S)(state.gyro_bias, 3))) {
        violation(run, 5);
      }
      h = fnv1a(h, &state, sizeof state);
    } else if (which == 1) {   /* mk_est_step */
      int nonfinite = bad_config || bad_state || !CAT(all_finite_, S)(counts, 2)
                      || !CAT(all_finite_, S)(gyro, 3) || !CAT(all_finite_, S)(acc, 3)
                      || !CAT(all_finite_, S)(u, 2) || !isfinite(ts);
      memset(out_s, 0x55, sizeof out_s);
      code = CAT(mk_est_step_, S)(null_arg == 1 ? NULL : &state, null_arg == 2 ? NULL : counts,
                                  null_arg == 3 ? NULL : gyro, null_arg == 4 ? NULL : acc,
                                  null_arg == 5 ? NULL : u, null_arg == 6 ? NULL : &config, ts,
                                  null_arg == 7 ? NULL : out_s);
      CAT(check_, S)(run, base + 1, code, documented, null_arg >= 1 && null_arg <= 7,
                     nonfinite, bad_cpt);
      if (code != MK_OK) {
        if (memcmp(&state, &before, sizeof state) != 0) {
          violation(run, 6);             /* the state unchanged on an error */
        }
        if (null_arg != 7 && !CAT(all_zero_, S)(out_s, 8)) {
          violation(run, 7);             /* s zero on an error */
        }
      } else {
        if (!(CAT(all_finite_, S)(out_s, 8) && CAT(all_finite_, S)(state.s, 8)
              && CAT(all_finite_, S)(state.gyro_bias, 3))) {
          violation(run, 8);
        }
        if (memcmp(out_s, state.s, sizeof out_s) != 0) {
          violation(run, 9);             /* s is the new estimate */
        }
        if (!(ts > (T)0) && memcmp(&state, &before, sizeof state) != 0) {
          violation(run, 10);             /* ts <= 0 leaves the state as it is */
        }
      }
      h = fnv1a(h, &state, sizeof state);
      h = fnv1a(h, out_s, sizeof out_s);
    } else if (which == 2) {   /* mk_est_predict */
      int nonfinite = !CAT(all_finite_, S)(s, 8) || !CAT(all_finite_, S)(u, 2) || !isfinite(ts);
      memset(ahead, 0x55, sizeof ahead);
      code = CAT(mk_est_predict_, S)(null_arg == 1 ? NULL : s, null_arg == 2 ? NULL : u, ts,
                                     null_arg == 3 ? NULL : ahead);
      CAT(check_, S)(run, base + 2, code, documented, null_arg >= 1 && null_arg <= 3,
                     nonfinite, 0);
      if (code != MK_OK && null_arg != 3 && !CAT(all_zero_, S)(ahead, 8)) {
        violation(run, 11);
      } else if (code == MK_OK && !CAT(all_finite_, S)(ahead, 8)) {
        violation(run, 12);
      }
      h = fnv1a(h, ahead, sizeof ahead);
    } else {                   /* mk_est_readings */
      int nonfinite = bad_config || !CAT(all_finite_, S)(s, 8) || !CAT(all_finite_, S)(u, 2);
      memset(out_gyro, 0x55, sizeof out_gyro);
      memset(out_acc, 0x55, sizeof out_acc);
      code = CAT(mk_est_readings_, S)(null_arg == 1 ? NULL : s, null_arg == 2 ? NULL : u,
                                      null_arg == 3 ? NULL : &config,
                                      null_arg == 4 ? NULL : out_gyro,
                                      null_arg == 5 ? NULL : out_acc);
      CAT(check_, S)(run, base + 3, code, documented, null_arg >= 1 && null_arg <= 5,
                     nonfinite, bad_cpt);
      if (code != MK_OK) {
        if ((null_arg != 4 && !CAT(all_zero_, S)(out_gyro, 3))
            || (null_arg != 5 && !CAT(all_zero_, S)(out_acc, 3))) {
          violation(run, 13);
        }
      } else if (!(CAT(all_finite_, S)(out_gyro, 3) && CAT(all_finite_, S)(out_acc, 3))) {
        violation(run, 14);
      }
      h = fnv1a(h, out_gyro, sizeof out_gyro);
      h = fnv1a(h, out_acc, sizeof out_acc);
    }
    /* the inputs are never written */
    if (memcmp(&config, &config_copy, sizeof config) != 0 || memcmp(in_copy, pose, sizeof pose)
        || memcmp(in_copy + 2, counts, sizeof counts) || memcmp(in_copy + 4, gyro, sizeof gyro)
        || memcmp(in_copy + 7, acc, sizeof acc) || memcmp(in_copy + 10, u, sizeof u)
        || memcmp(in_copy + 12, s, sizeof s) || memcmp(in_copy + 20, &ts, sizeof ts)) {
      violation(run, 15);
    }
    h = fnv1a(h, &code, sizeof code);
    run->digest = fnv1a(run->digest, &h, sizeof h);
  }
}

#undef EST_STATE
#undef EST_CONFIG
#undef CAT
#undef CAT_
