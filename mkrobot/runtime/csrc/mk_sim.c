/* The closed loop (see mk_sim.h). Two separable parts meet here: the controller step
 * (measurement and controller state -> torque command and state rate; mk_sim_controller.c)
 * and the plant (state, applied torque, time -> state rate); between them the actuator
 * (delay, rate limit, saturation) and what the controller sees (noise, encoder quantization,
 * or the sensors through the estimator, and the predictor; mk_sim_sensing.c).
 *
 * Continuous mode: the controller sees the true state inside every RK4 stage; only the
 * saturation applies. Sampled mode, at each sample time t_k: measure, compute the command,
 * pass it through the actuator, hold it for `substeps` RK4 steps of the plant, advance q by
 * Euler. With no condition set, both modes are exactly the loop of the paper's figures. */
#include <float.h>
#include <math.h>
#include <string.h>

#include "mk_controller.h"
#include "mk_fused.h"
#include "mk_plant.h"
#include "mk_sim.h"
#include "mk_sim_controller.h"
#include "mk_sim_sensing.h"
#ifdef MK_SIM_FAMILY_PLANT
#include "mk_plant_family.h" /* plant 2: a family emitted at run time (a description's) */
#endif

#ifdef MK_SIM_FAMILY_PLANT
#define MK_SIM_PLANTS 2
#else
#define MK_SIM_PLANTS 1
#endif

size_t mk_sim_sizeof(int which)
{
  switch (which) {
  case 0:
    return sizeof(mk_sim_config);
  case 1:
    return sizeof(mk_sim_metrics);
  case 2:
    return sizeof(mk_sim_state);
  default:
    return 0;
  }
}

/* Entries of z: s and the controller's state. */
static int z_size(const mk_sim_config *c)
{
  return c->extended ? MK_SIM_Z : 8 + MK_SIM_NC;
}

/* ---- plant ---------------------------------------------------------------------------- */

int mk_sim_plant_rate(const mk_sim_config *c, const double s[8], const double u[2], double t,
                      double sdot[8])
{
  static const double none[3] = {0.0, 0.0, 0.0};
  int i;
  if (c->plant == 0) {
    return mk_dynamics_f64(s, u, sdot);
  }
#ifdef MK_SIM_FAMILY_PLANT
  if (c->plant == 2) {
    mk_plant_family(s, u, c->plant_params, t >= c->disturbance_start ? c->disturbance : none,
                    sdot);
  } else
#endif
  {
    mk_plant_paper(s, u, c->plant_params, t >= c->disturbance_start ? c->disturbance : none,
                   sdot);
  }
  for (i = 0; i < 8; ++i) {
    if (!(sdot[i] - sdot[i] == 0.0)) {
      return MK_SIM_PLANT_NONFINITE;
    }
  }
  return MK_OK;
}

/* ---- integration ---------------------------------------------------------------------- */

/* Rate of z = (s, q, xi): with the controller (on the true state) when u_held is NULL, else
 * with u_held and the controller's state frozen. u: the torque applied. (The extended law:
 * rate_extended.) */
static int rate(const mk_sim_config *c, const double z[MK_SIM_Z], double t, const double ref[8],
                const double *u_held, double dz[MK_SIM_Z], double u[2])
{
  int code, i;
  double dxc[MK_SIM_NC];
  for (i = 0; i < MK_SIM_NC; ++i) {
    dxc[i] = 0.0;
  }
  if (u_held) {
    u[0] = u_held[0];
    u[1] = u_held[1];
  } else {
    code = mk_sim_controller_step(c, z, z + 8, ref, u, dxc);
    if (code != MK_OK) {
      return code;
    }
    u[0] = mk_sim_clip(u[0], c->torque_limit);
    u[1] = mk_sim_clip(u[1], c->torque_limit);
  }
  code = mk_sim_plant_rate(c, z, u, t, dz);
  for (i = 0; i < MK_SIM_NC; ++i) {
    dz[8 + i] = dxc[i];
  }
  return code;
}

/* The same with the extended law's state z[8 ..] (frozen while u is held): the plant's part
 * through rate with the torque held. */
static int rate_extended(const mk_sim_config *c, const double z[MK_SIM_Z], double t,
                         const double ref[8], const double *u_held, double dz[MK_SIM_Z],
                         double u[2])
{
  int code, i;
  double dxc[MK_SIM_EXT];
  for (i = 0; i < MK_SIM_EXT; ++i) {
    dxc[i] = 0.0;
  }
  if (!u_held) {
    code = mk_sim_ext_rate(c, z, z + 8, ref, u, dxc);
    if (code != MK_OK) {
      return code;
    }
    u[0] = mk_sim_clip(u[0], c->torque_limit);
    u[1] = mk_sim_clip(u[1], c->torque_limit);
    u_held = u;
  }
  code = rate(c, z, t, ref, u_held, dz, u);
  for (i = 0; i < MK_SIM_EXT; ++i) {
    dz[8 + i] = dxc[i];
  }
  return code;
}

/* The rate of the first n entries of z: rate (n = 8 + MK_SIM_NC) or rate_extended
 * (n = MK_SIM_Z). */
static inline int stage_rate(const mk_sim_config *c, int n, const double z[MK_SIM_Z], double t,
                             const double ref[8], const double *u_held, double dz[MK_SIM_Z],
                             double u[2])
{
  return n == 8 + MK_SIM_NC ? rate(c, z, t, ref, u_held, dz, u)
                            : rate_extended(c, z, t, ref, u_held, dz, u);
}

/* One RK4 step of the first n entries of z (n a constant at each call: 8 + MK_SIM_NC, or
 * MK_SIM_Z). */
static inline int rk4_n(const mk_sim_config *c, double z[MK_SIM_Z], double t,
                        const double *ref0, const double *ref_mid, const double *ref1,
                        const double *u_held, double u0[2], int n)
{
  double k1[MK_SIM_Z], k2[MK_SIM_Z], k3[MK_SIM_Z], k4[MK_SIM_Z], tmp[MK_SIM_Z], u[2], h = c->h;
  int i, code;
  code = stage_rate(c, n, z, t, ref0, u_held, k1, u0);
  if (code != MK_OK) {
    return code;
  }
  for (i = 0; i < n; ++i) {
    tmp[i] = z[i] + 0.5 * h * k1[i];
  }
  if ((code = stage_rate(c, n, tmp, t + 0.5 * h, ref_mid, u_held, k2, u)) != MK_OK) {
    return code;
  }
  for (i = 0; i < n; ++i) {
    tmp[i] = z[i] + 0.5 * h * k2[i];
  }
  if ((code = stage_rate(c, n, tmp, t + 0.5 * h, ref_mid, u_held, k3, u)) != MK_OK) {
    return code;
  }
  for (i = 0; i < n; ++i) {
    tmp[i] = z[i] + h * k3[i];
  }
  if ((code = stage_rate(c, n, tmp, t + h, ref1, u_held, k4, u)) != MK_OK) {
    return code;
  }
  for (i = 0; i < n; ++i) {
    z[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
  }
  return MK_OK;
}

/* The fused path (generated mk_fused_f64.c): one RK4 step with the controller and the plant
 * evaluated together at each stage's state, for the controller on the true state
 * (continuous mode) in f64, for the paper's laws (the extended law takes the separate
 * path); refs: the step's three reference rows (t, t + h/2, t + h).
 * MK_OK with z advanced and u0 (the torque applied at t) written, or MK_FUSED_SEPARATE
 * where the separate path (rk4) must decide the step, so both paths fail alike. */
static int fused_step(const mk_sim_config *c, double z[8 + MK_SIM_NC], double t,
                      const double refs[24], double u0[2])
{
  static const double none[3] = {0.0, 0.0, 0.0};
  double w[9];
  const double times[3] = {t, t + 0.5 * c->h, t + c->h};
  int i, j;
  if (c->use_f32 || c->extended) {
    return MK_FUSED_SEPARATE;
  }
  if (c->plant == 0) {
    return mk_fused_step_f64(z, refs, c->gains, c->eps, c->torque_limit, c->h, z, u0);
  }
  for (j = 0; j < 3; ++j) {
    const double *d = times[j] >= c->disturbance_start ? c->disturbance : none;
    for (i = 0; i < 3; ++i) {
      w[3 * j + i] = d[i];
    }
  }
#ifdef MK_FUSED_FAMILY_PARAMS
  /* the fused kernels of a description hold its own family (the loop's plant 2) */
  if (c->plant != 2) {
    return MK_FUSED_SEPARATE;
  }
  return mk_fused_step_family_f64(z, refs, c->gains, c->eps, c->torque_limit, c->h,
                                  c->plant_params, w, z, u0);
#else
  if (c->plant != 1) {
    return MK_FUSED_SEPARATE;
  }
  return mk_fused_step_paper_f64(z, refs, c->gains, c->eps, c->torque_limit, c->h,
                                 c->plant_params, w, z, u0);
#endif
}

static int rk4(const mk_sim_config *c, double z[MK_SIM_Z], double t, const double *ref0,
               const double *ref_mid, const double *ref1, const double *u_held, double u0[2])
{
  if (c->extended) {
    return rk4_n(c, z, t, ref0, ref_mid, ref1, u_held, u0, MK_SIM_Z);
  }
  return rk4_n(c, z, t, ref0, ref_mid, ref1, u_held, u0, 8 + MK_SIM_NC);
}

static int bounded(const mk_sim_config *c, const double z[MK_SIM_Z], double limit)
{
  int i, n = z_size(c);
  for (i = 0; i < n; ++i) {
    if (!(fabs(z[i]) <= limit)) {
      return 0;
    }
  }
  return 1;
}

/* ---- rows and metrics ----------------------------------------------------------------- */

static double row_time(const mk_sim_config *c, int64_t k)
{
  return (double)k * c->h * (double)c->substeps;
}

/* Metrics of row k (true state z, applied u, reference ref); 1 when the error is past the
 * error limit. */
static int account(const mk_sim_config *c, mk_sim_metrics *m, int64_t k, const double z[MK_SIM_Z],
                   const double u[2], const double ref[8])
{
  double t = row_time(c, k);
  double err = hypot(z[0] - ref[0], z[1] - ref[1]);
  double torque = fabs(u[0]) > fabs(u[1]) ? fabs(u[0]) : fabs(u[1]);
  double eta123 = fabs(z[5] + z[6] + z[7]);
  m->last_index = k;
  m->t_last = t;
  m->final_error = err;
  if (err > m->max_error) {
    m->max_error = err;
  }
  if (t > c->metrics_after) {
    m->rows_after += 1;
    m->sum_sq_error_after += err * err;
    if (err > m->max_error_after) {
      m->max_error_after = err;
    }
  }
  if (torque > m->peak_torque) {
    m->peak_torque = torque;
  }
  m->sum_sq_torque += u[0] * u[0] + u[1] * u[1];
  if (fabs(z[4]) > m->max_abs_alpha) {
    m->max_abs_alpha = fabs(z[4]);
  }
  if (eta123 < m->min_abs_eta123) {
    m->min_abs_eta123 = eta123;
  }
  return !(err <= c->error_limit);
}

typedef struct {
  int64_t *k;
  double *s, *q, *u, *xi, *raw, *seen;
  int64_t capacity, written;
  int32_t extended;
} rows_out;

static void record(rows_out *out, int64_t k, const double z[MK_SIM_Z], const double u[2],
                   const double raw[MK_SIM_RAW], const double seen[8])
{
  int64_t r = out->written;
  int i;
  if (r < out->capacity && out->raw) {
    for (i = 0; i < MK_SIM_RAW; ++i) {
      out->raw[MK_SIM_RAW * r + i] = raw[i];
    }
  }
  if (r < out->capacity && out->seen) {
    for (i = 0; i < 8; ++i) {
      out->seen[8 * r + i] = seen[i];
    }
  }
  if (r < out->capacity && out->xi) {
    const double *own = z + 8 + (out->extended ? 13 : 1);
    for (i = 0; i < MK_SIM_OWN; ++i) {
      out->xi[MK_SIM_OWN * r + i] = own[i];
    }
  }
  if (r >= out->capacity) {
    return;
  }
  if (out->k) {
    out->k[r] = k;
  }
  if (out->s) {
    for (i = 0; i < 8; ++i) {
      out->s[8 * r + i] = z[i];
    }
  }
  if (out->q) {
    out->q[r] = z[8];
  }
  if (out->u) {
    out->u[2 * r] = u[0];
    out->u[2 * r + 1] = u[1];
  }
  out->written = r + 1;
}

/* ---- the run -------------------------------------------------------------------------- */

int mk_sim_own_states(void)
{
  return MK_SIM_OWN;
}

int mk_sim_start(const mk_sim_config *c, mk_sim_state *st)
{
  int i;
  memset(st, 0, sizeof *st);
  st->m.finished = 1;
  st->m.fail_code = MK_SIM_BAD_CONFIG;
  if (c->n_steps < 1 || c->record_every < 1 || c->substeps < 1 || !(c->h > 0.0)
      || c->plant < 0 || c->plant > MK_SIM_PLANTS || c->delay_samples < 0
      || c->delay_samples > MK_SIM_MAX_DELAY || c->encoder_counts < 0
      || !(c->torque_limit > 0.0) || !(c->torque_rate_limit > 0.0)) {
    return MK_SIM_BAD_CONFIG;
  }
  if (!c->sampled && (c->substeps != 1 || c->delay_samples || c->encoder_counts
                      || c->torque_rate_limit < INFINITY || c->noise_std[0] > 0.0
                      || c->noise_std[1] > 0.0 || c->noise_std[2] > 0.0)) {
    return MK_SIM_BAD_CONFIG;
  }
  if (c->plant == 0 && (c->disturbance[0] != 0.0 || c->disturbance[1] != 0.0
                        || c->disturbance[2] != 0.0)) {
    return MK_SIM_BAD_CONFIG;
  }
  if (c->sensors < 0 || c->sensors > 1 || c->predict < 0 || c->predict > 1
      || ((c->sensors || c->predict) && !c->sampled)
      || (c->sensors && !(c->sensor.counts_per_turn > 0.0))
      || (c->extended && c->delay_samples > 1 && !c->predict)) {
    return MK_SIM_BAD_CONFIG;
  }
  if (c->extended < 0 || c->extended > 1 || (c->extended && mk_sim_ext_init(c, st->z + 8) != MK_OK)
      || (!c->extended && mk_sim_controller_init(c, st->z + 8) != MK_OK)) {
    return MK_SIM_BAD_CONFIG;
  }
  for (i = 0; i < 8; ++i) {
    st->z[i] = c->s0[i];
  }
  mk_rng_seed(&st->rng, c->noise_seed);
  st->m.min_abs_eta123 = INFINITY;
  st->m.finished = 0;
  st->m.fail_code = MK_OK;
  return MK_OK;
}

/* The torque of sample k from the true state z: measurement, controller, actuator. The
 * extended law's state xc is advanced here by one sample; the paper's laws' state (q, xi) is
 * advanced by the caller with dxc (0 for the extended law). */
static int sample_torque(const mk_sim_config *c, mk_sim_state *st, const double z[MK_SIM_Z],
                         int64_t k, double *xc, const double ref[8], double u[2],
                         double dxc[MK_SIM_NC], double seen[8])
{
  double meas[8], cmd[2];
  int code, i;
  for (i = 0; i < MK_SIM_NC; ++i) {
    dxc[i] = 0.0;
  }
  code = mk_sim_see(c, st, z, k, meas);
  for (i = 0; i < 8; ++i) {
    seen[i] = meas[i];
  }
  if (code == MK_OK && c->predict && c->delay_samples > 0) {
    code = mk_sim_predict_ahead(c, st, meas);
  }
  if (code != MK_OK) {
    u[0] = u[1] = 0.0;
    return code;
  }
  if (c->extended) {
    code = mk_sim_ext_step(c, meas, xc, ref, c->h * c->substeps, cmd);
  } else {
    code = mk_sim_controller_step(c, meas, z + 8, ref, cmd, dxc);
  }
  if (code != MK_OK) {
    u[0] = u[1] = 0.0;
    for (i = 0; i < MK_SIM_NC; ++i) {
      dxc[i] = 0.0;
    }
    return code;
  }
  mk_sim_actuator(c, st, cmd, u);
  return MK_OK;
}

static void finish(mk_sim_state *st, int code)
{
  st->m.fail_code = code;
  st->m.finished = 1;
}

int64_t mk_sim_advance(const mk_sim_config *c, mk_sim_state *st, const double *ref,
                       int64_t count, int64_t *k_out, double *s_out, double *q_out,
                       double *u_out, double *xi_out, double *raw_out, double *seen_out,
                       int64_t capacity)
{
  rows_out out;
  int64_t k0 = st->k, end = st->k + count;
  double zk[MK_SIM_Z], u[2], dxc[MK_SIM_NC], seen[8];
  int code, j;
  out.k = k_out;
  out.s = s_out;
  out.q = q_out;
  out.u = u_out;
  out.xi = MK_SIM_OWN ? xi_out : 0;
  out.raw = raw_out;
  out.seen = seen_out;
  out.extended = c->extended;
  out.capacity = capacity;
  out.written = 0;
  if (st->m.finished) {
    return 0;
  }
  if (end > c->n_steps) {
    end = c->n_steps;
  }
  for (; st->k < end; ++st->k) {
    int64_t k = st->k;
    double t = row_time(c, k);
    const double *r = ref + (c->sampled ? 8 : 16) * (k - k0);
    memcpy(zk, st->z, sizeof(double) * (size_t)z_size(c));
    memcpy(seen, zk, sizeof seen);
    if (c->sampled) {
      code = sample_torque(c, st, zk, k, st->z + 8, r, u, dxc, seen);
      for (j = 0; j < c->substeps && code == MK_OK; ++j) {
        double unused[2];
        code = rk4(c, st->z, t + j * c->h, r, r, r, u, unused);
      }
      for (j = 0; j < MK_SIM_NC && !c->extended; ++j) {
        st->z[8 + j] += c->h * c->substeps * dxc[j];
      }
    } else {
      code = fused_step(c, st->z, t, r, u);
      if (code != MK_OK) {
        code = rk4(c, st->z, t, r, r + 8, r + 16, 0, u);
      }
    }
    if (account(c, &st->m, k, zk, u, r) && code == MK_OK) {
      code = MK_SIM_LOST_TRACK;
    }
    if (code == MK_OK && !bounded(c, st->z, c->divergence_limit)) {
      code = MK_SIM_DIVERGED;
    }
    if (code != MK_OK || k % c->record_every == 0) {
      record(&out, k, zk, u, st->raw, seen);
    }
    if (code != MK_OK) {
      finish(st, code);
      st->m.rows += out.written;
      return out.written;
    }
  }
  if (st->k == c->n_steps) {
    int64_t k = st->k;
    const double *r = ref + (c->sampled ? 8 : 16) * (k - k0);
    memcpy(zk, st->z, sizeof zk);
    memcpy(seen, zk, sizeof seen);
    if (c->sampled) {
      code = sample_torque(c, st, st->z, k, zk + 8, r, u, dxc, seen);
    } else {
      double dxc[MK_SIM_Z - 8];
      code = mk_sim_controller_rate(c, st->z, st->z + 8, r, u, dxc);
      u[0] = mk_sim_clip(u[0], c->torque_limit);
      u[1] = mk_sim_clip(u[1], c->torque_limit);
    }
    if (account(c, &st->m, k, st->z, u, r) && code == MK_OK) {
      code = MK_SIM_LOST_TRACK;
    }
    record(&out, k, st->z, u, st->raw, seen);
    finish(st, code);
  }
  st->m.rows += out.written;
  return out.written;
}

void mk_sim_read(const mk_sim_state *st, mk_sim_metrics *m)
{
  *m = st->m;
}
