/* The closed loop (see mk_sim.h). Two separable parts meet here: the controller step
 * (measurement and controller state -> torque command and state rate) and the plant
 * (state, applied torque, time -> state rate); between them the actuator (delay, rate limit,
 * saturation) and the sensor (noise, encoder quantization).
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
#ifdef MK_SIM_FAMILY_PLANT
#include "mk_plant_family.h" /* plant 2: a family emitted at run time (a description's) */
#endif

#define MK_TWO_PI 6.283185307179586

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

/* ---- controller step ---------------------------------------------------------------- */

#if MK_SIM_OWN
/* The paper's laws for an output with states of its own (mk_controller_rate): u and the
 * rate of the controller's state xc = (q, xi). */
static int controller_step(const mk_sim_config *c, const double meas[8], const double *xc,
                           const double ref[8], double u[2], double *dxc)
{
  int i, code;
  if (c->use_f32) {
    mk_controller_state_f32 st, rate;
    float sf[8], reff[8], gainsf[6], epsf[2], uf[2];
    for (i = 0; i < 8; ++i) {
      sf[i] = (float)meas[i];
      reff[i] = (float)ref[i];
    }
    for (i = 0; i < 6; ++i) {
      gainsf[i] = (float)c->gains[i];
    }
    epsf[0] = (float)c->eps[0];
    epsf[1] = (float)c->eps[1];
    st.q = (float)xc[0];
    for (i = 0; i < MK_SIM_OWN; ++i) {
      st.xi[i] = (float)xc[1 + i];
    }
    code = mk_controller_rate_f32(&st, sf, reff, gainsf, epsf, uf, &rate);
    u[0] = uf[0];
    u[1] = uf[1];
    dxc[0] = rate.q;
    for (i = 0; i < MK_SIM_OWN; ++i) {
      dxc[1 + i] = rate.xi[i];
    }
    return code;
  } else {
    mk_controller_state_f64 st, rate;
    st.q = xc[0];
    for (i = 0; i < MK_SIM_OWN; ++i) {
      st.xi[i] = xc[1 + i];
    }
    code = mk_controller_rate_f64(&st, meas, ref, c->gains, c->eps, u, &rate);
    dxc[0] = rate.q;
    for (i = 0; i < MK_SIM_OWN; ++i) {
      dxc[1 + i] = rate.xi[i];
    }
    return code;
  }
}

/* The controller's state at the start (mk_controller_init on s0, q0). */
static int controller_init(const mk_sim_config *c, double xc[MK_SIM_NC])
{
  int i, code;
  if (c->use_f32) {
    mk_controller_state_f32 st;
    float sf[8];
    for (i = 0; i < 8; ++i) {
      sf[i] = (float)c->s0[i];
    }
    code = mk_controller_init_f32(&st, sf, (float)c->q0);
    xc[0] = st.q;
    for (i = 0; i < MK_SIM_OWN; ++i) {
      xc[1 + i] = st.xi[i];
    }
  } else {
    mk_controller_state_f64 st;
    code = mk_controller_init_f64(&st, c->s0, c->q0);
    xc[0] = st.q;
    for (i = 0; i < MK_SIM_OWN; ++i) {
      xc[1 + i] = st.xi[i];
    }
  }
  return code;
}
#else
static int controller_step(const mk_sim_config *c, const double meas[8], const double *xc,
                           const double ref[8], double u[2], double *dxc)
{
  int i, code;
  double q = xc[0];
  double *qdot = dxc;
  if (c->use_f32) {
    float sf[8], reff[8], gainsf[6], epsf[2], uf[2], qdf;
    for (i = 0; i < 8; ++i) {
      sf[i] = (float)meas[i];
      reff[i] = (float)ref[i];
    }
    for (i = 0; i < 6; ++i) {
      gainsf[i] = (float)c->gains[i];
    }
    epsf[0] = (float)c->eps[0];
    epsf[1] = (float)c->eps[1];
    code = mk_control_f32(sf, (float)q, reff, gainsf, epsf, uf, &qdf);
    u[0] = uf[0];
    u[1] = uf[1];
    *qdot = qdf;
    return code;
  }
  return mk_control_f64(meas, q, ref, c->gains, c->eps, u, qdot);
}

static int controller_init(const mk_sim_config *c, double xc[MK_SIM_NC])
{
  xc[0] = c->q0;
  return MK_OK;
}
#endif

/* ---- the extended law (mk_ext_*): its state is z[8 ..] --------------------------------- */

static void ext_state_f64(const double x[MK_SIM_EXT], mk_ext_state_f64 *st)
{
  st->q = x[0];
  st->integral[0] = x[1];
  st->integral[1] = x[2];
  st->velocity[0] = x[3];
  st->velocity[1] = x[4];
  st->acceleration[0] = x[5];
  st->acceleration[1] = x[6];
  st->disturbance[0] = x[7];
  st->disturbance[1] = x[8];
  st->last_torque[0] = x[9];
  st->last_torque[1] = x[10];
  st->acting[0] = x[11];
  st->acting[1] = x[12];
#if MK_SIM_OWN
  st->point[0] = x[13];
  st->point[1] = x[14];
#endif
}

static void ext_values_f64(const mk_ext_state_f64 *st, double x[MK_SIM_EXT])
{
  x[0] = st->q;
  x[1] = st->integral[0];
  x[2] = st->integral[1];
  x[3] = st->velocity[0];
  x[4] = st->velocity[1];
  x[5] = st->acceleration[0];
  x[6] = st->acceleration[1];
  x[7] = st->disturbance[0];
  x[8] = st->disturbance[1];
  x[9] = st->last_torque[0];
  x[10] = st->last_torque[1];
  x[11] = st->acting[0];
  x[12] = st->acting[1];
#if MK_SIM_OWN
  x[13] = st->point[0];
  x[14] = st->point[1];
#endif
}

static void ext_state_f32(const double x[MK_SIM_EXT], mk_ext_state_f32 *st)
{
  st->q = (float)x[0];
  st->integral[0] = (float)x[1];
  st->integral[1] = (float)x[2];
  st->velocity[0] = (float)x[3];
  st->velocity[1] = (float)x[4];
  st->acceleration[0] = (float)x[5];
  st->acceleration[1] = (float)x[6];
  st->disturbance[0] = (float)x[7];
  st->disturbance[1] = (float)x[8];
  st->last_torque[0] = (float)x[9];
  st->last_torque[1] = (float)x[10];
  st->acting[0] = (float)x[11];
  st->acting[1] = (float)x[12];
#if MK_SIM_OWN
  st->point[0] = (float)x[13];
  st->point[1] = (float)x[14];
#endif
}

static void ext_values_f32(const mk_ext_state_f32 *st, double x[MK_SIM_EXT])
{
  x[0] = st->q;
  x[1] = st->integral[0];
  x[2] = st->integral[1];
  x[3] = st->velocity[0];
  x[4] = st->velocity[1];
  x[5] = st->acceleration[0];
  x[6] = st->acceleration[1];
  x[7] = st->disturbance[0];
  x[8] = st->disturbance[1];
  x[9] = st->last_torque[0];
  x[10] = st->last_torque[1];
  x[11] = st->acting[0];
  x[12] = st->acting[1];
#if MK_SIM_OWN
  x[13] = st->point[0];
  x[14] = st->point[1];
#endif
}

/* The law's config from the loop's: no torque limit is the precision's largest number. */
static void ext_config_f64(const mk_sim_config *c, mk_ext_config_f64 *e)
{
  int i;
  for (i = 0; i < 8; ++i) {
    e->gains[i] = c->ext_gains[i];
  }
  for (i = 0; i < 2; ++i) {
    e->eps[i] = c->eps[i];
    e->observer_bandwidth[i] = c->ext_bandwidth[i];
  }
  e->torque_limit = c->torque_limit < DBL_MAX ? c->torque_limit : DBL_MAX;
  e->antiwindup_residual = c->antiwindup_residual;
  e->one_sample_delay = (c->delay_samples > 0 && !c->predict) ? 1.0 : 0.0;
}

static void ext_config_f32(const mk_sim_config *c, mk_ext_config_f32 *e)
{
  int i;
  for (i = 0; i < 8; ++i) {
    e->gains[i] = (float)c->ext_gains[i];
  }
  for (i = 0; i < 2; ++i) {
    e->eps[i] = (float)c->eps[i];
    e->observer_bandwidth[i] = (float)c->ext_bandwidth[i];
  }
  e->torque_limit = c->torque_limit < FLT_MAX ? (float)c->torque_limit : FLT_MAX;
  e->antiwindup_residual = (float)c->antiwindup_residual;
  e->one_sample_delay = (c->delay_samples > 0 && !c->predict) ? 1.0f : 0.0f;
}

/* u and the rate of the law's state x (mk_ext_rate). */
static int ext_rate(const mk_sim_config *c, const double meas[8], const double x[MK_SIM_EXT],
                    const double ref[8], double u[2], double rate[MK_SIM_EXT])
{
  int i, code;
  if (c->use_f32) {
    mk_ext_state_f32 st, dst;
    mk_ext_config_f32 e;
    float sf[8], reff[8], uf[2];
    for (i = 0; i < 8; ++i) {
      sf[i] = (float)meas[i];
      reff[i] = (float)ref[i];
    }
    ext_state_f32(x, &st);
    ext_config_f32(c, &e);
    code = mk_ext_rate_f32(&st, sf, reff, &e, uf, &dst);
    u[0] = uf[0];
    u[1] = uf[1];
    ext_values_f32(&dst, rate);
  } else {
    mk_ext_state_f64 st, dst;
    mk_ext_config_f64 e;
    ext_state_f64(x, &st);
    ext_config_f64(c, &e);
    code = mk_ext_rate_f64(&st, meas, ref, &e, u, &dst);
    ext_values_f64(&dst, rate);
  }
  return code;
}

/* u from the measurement, and x advanced by the sample time ts (mk_ext_step). */
static int ext_step(const mk_sim_config *c, const double meas[8], double x[MK_SIM_EXT],
                    const double ref[8], double ts, double u[2])
{
  int i, code;
  if (c->use_f32) {
    mk_ext_state_f32 st;
    mk_ext_config_f32 e;
    float sf[8], reff[8], uf[2];
    for (i = 0; i < 8; ++i) {
      sf[i] = (float)meas[i];
      reff[i] = (float)ref[i];
    }
    ext_state_f32(x, &st);
    ext_config_f32(c, &e);
    code = mk_ext_step_f32(&st, sf, reff, &e, (float)ts, uf);
    u[0] = uf[0];
    u[1] = uf[1];
    ext_values_f32(&st, x);
  } else {
    mk_ext_state_f64 st;
    mk_ext_config_f64 e;
    ext_state_f64(x, &st);
    ext_config_f64(c, &e);
    code = mk_ext_step_f64(&st, meas, ref, &e, ts, u);
    ext_values_f64(&st, x);
  }
  return code;
}

/* The law's state at the start (mk_ext_init on s0, q0). */
static int ext_init(const mk_sim_config *c, double x[MK_SIM_EXT])
{
  int i, code;
  if (c->use_f32) {
    mk_ext_state_f32 st;
    float sf[8];
    for (i = 0; i < 8; ++i) {
      sf[i] = (float)c->s0[i];
    }
    code = mk_ext_init_f32(&st, sf, (float)c->q0);
    ext_values_f32(&st, x);
  } else {
    mk_ext_state_f64 st;
    code = mk_ext_init_f64(&st, c->s0, c->q0);
    ext_values_f64(&st, x);
  }
  return code;
}

/* The controller in continuous time: u and the rate of its state xc (z[8 ..]). */
static int controller_rate(const mk_sim_config *c, const double meas[8], const double *xc,
                           const double ref[8], double u[2], double *dxc)
{
  if (c->extended) {
    return ext_rate(c, meas, xc, ref, u, dxc);
  }
  return controller_step(c, meas, xc, ref, u, dxc);
}

/* Entries of z: s and the controller's state. */
static int z_size(const mk_sim_config *c)
{
  return c->extended ? MK_SIM_Z : 8 + MK_SIM_NC;
}

/* ---- plant ---------------------------------------------------------------------------- */

static int plant_rate(const mk_sim_config *c, const double s[8], const double u[2], double t,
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

/* ---- actuator and sensor -------------------------------------------------------------- */

static double clip(double x, double limit)
{
  return x > limit ? limit : (x < -limit ? -limit : x);
}

/* The torque applied for this sample from the command computed now: delayed by
 * delay_samples (zero torque until the first command arrives), rate limited, saturated. */
static void actuator(const mk_sim_config *c, mk_sim_state *st, const double cmd[2],
                     double out[2])
{
  int i;
  double sample_time = c->h * c->substeps;
  for (i = 0; i < 2; ++i) {
    out[i] = cmd[i];
  }
  if (c->delay_samples > 0) {
    double *slot = st->fifo[st->fifo_head];
    for (i = 0; i < 2; ++i) {
      out[i] = slot[i];
      slot[i] = cmd[i];
    }
    st->fifo_head = (st->fifo_head + 1) % c->delay_samples;
  }
  if (c->torque_rate_limit < INFINITY) {
    for (i = 0; i < 2; ++i) {
      out[i] = st->u_prev[i] + clip(out[i] - st->u_prev[i], c->torque_rate_limit * sample_time);
    }
  }
  for (i = 0; i < 2; ++i) {
    out[i] = clip(out[i], c->torque_limit);
    st->u_prev[i] = out[i];
  }
}

/* What the controller sees of the true state s: noise, then the encoders' quantization. */
static void measure(const mk_sim_config *c, mk_sim_state *st, const double s[8], double meas[8])
{
  static const int group[8] = {0, 0, 1, 1, 1, 2, 2, 2};
  int i;
  for (i = 0; i < 8; ++i) {
    meas[i] = s[i];
    if (c->noise_std[group[i]] > 0.0) {
      meas[i] += c->noise_std[group[i]] * mk_rng_normal(&st->rng);
    }
  }
  if (c->encoder_counts > 0) {
    double count = MK_TWO_PI / c->encoder_counts;
    meas[2] = floor(meas[2] / count + 0.5) * count;
    meas[3] = floor(meas[3] / count + 0.5) * count;
  }
}

/* ---- sensors, estimator, predictor ---------------------------------------------------- */

static void est_config_f64(const mk_sim_config *c, mk_est_config_f64 *e)
{
  int i, j;
  for (i = 0; i < 9; ++i) {
    for (j = 0; j < 8; ++j) {
      e->gains[i][j] = c->est_gains[8 * i + j];
    }
  }
  e->counts_per_turn = c->sensor.counts_per_turn;
  for (i = 0; i < 3; ++i) {
    e->imu_position[i] = c->est_imu_position[i];
  }
}

static void est_config_f32(const mk_sim_config *c, mk_est_config_f32 *e)
{
  int i, j;
  for (i = 0; i < 9; ++i) {
    for (j = 0; j < 8; ++j) {
      e->gains[i][j] = (float)c->est_gains[8 * i + j];
    }
  }
  e->counts_per_turn = (float)c->sensor.counts_per_turn;
  for (i = 0; i < 3; ++i) {
    e->imu_position[i] = (float)c->est_imu_position[i];
  }
}

/* The estimator on the raw readings st->raw: started (first) or advanced by ts with the
 * torque applied over the last sample (st->u_prev), in the controller's precision. */
static int est_update(const mk_sim_config *c, mk_sim_state *st, int first, double ts)
{
  const double *counts = st->raw, *gyro = st->raw + 2, *acc = st->raw + 5;
  int i, code;
  if (c->use_f32) {
    mk_est_state_f32 e;
    mk_est_config_f32 cfg;
    float cf[2], gf[3], af[3], uf[2], pose[2], sf[8];
    for (i = 0; i < 8; ++i) {
      e.s[i] = (float)st->est[i];
    }
    for (i = 0; i < 3; ++i) {
      e.gyro_bias[i] = (float)st->est[8 + i];
      gf[i] = (float)gyro[i];
      af[i] = (float)acc[i];
    }
    for (i = 0; i < 2; ++i) {
      cf[i] = (float)counts[i];
      uf[i] = (float)st->u_prev[i];
      pose[i] = (float)c->s0[i];
    }
    est_config_f32(c, &cfg);
    code = first ? mk_est_init_f32(&e, pose, cf, af, &cfg)
                 : mk_est_step_f32(&e, cf, gf, af, uf, &cfg, (float)ts, sf);
    for (i = 0; i < 8; ++i) {
      st->est[i] = e.s[i];
    }
    for (i = 0; i < 3; ++i) {
      st->est[8 + i] = e.gyro_bias[i];
    }
  } else {
    mk_est_state_f64 e;
    mk_est_config_f64 cfg;
    double sv[8];
    for (i = 0; i < 8; ++i) {
      e.s[i] = st->est[i];
    }
    for (i = 0; i < 3; ++i) {
      e.gyro_bias[i] = st->est[8 + i];
    }
    est_config_f64(c, &cfg);
    code = first ? mk_est_init_f64(&e, c->s0, counts, acc, &cfg)
                 : mk_est_step_f64(&e, counts, gyro, acc, st->u_prev, &cfg, ts, sv);
    for (i = 0; i < 8; ++i) {
      st->est[i] = e.s[i];
    }
    for (i = 0; i < 3; ++i) {
      st->est[8 + i] = e.gyro_bias[i];
    }
  }
  return code;
}

/* What the controller sees of sample k at the true state z: the measured state (measure),
 * or the sensors read and the estimator's state. */
static int see(const mk_sim_config *c, mk_sim_state *st, const double z[MK_SIM_Z], int64_t k,
               double meas[8])
{
  double sdot[8];
  int i, code;
  if (!c->sensors) {
    measure(c, st, z, meas);
    return MK_OK;
  }
  /* the accelerometer feels the torque acting just before the sample */
  code = plant_rate(c, z, st->u_prev, (double)k * c->h * (double)c->substeps, sdot);
  if (code != MK_OK) {
    return code;
  }
  mk_sensors_read(&c->sensor, st->walk, &st->rng, z, sdot + 5, st->raw, st->raw + 2,
                  st->raw + 5);
  code = est_update(c, st, k == 0, c->h * c->substeps);
  for (i = 0; i < 8; ++i) {
    meas[i] = st->est[i];
  }
  return code;
}

/* s advanced through the delay_samples commands in flight (the actuator's queue, each
 * clipped as the controller knows its limit): the state at which the command computed now
 * will act. */
static int predict_ahead(const mk_sim_config *c, const mk_sim_state *st, double s[8])
{
  int i, j, code = MK_OK;
  double ts = c->h * c->substeps;
  for (j = 0; j < c->delay_samples && code == MK_OK; ++j) {
    const double *cmd = st->fifo[(st->fifo_head + j) % c->delay_samples];
    double u[2], next[8];
    u[0] = clip(cmd[0], c->torque_limit);
    u[1] = clip(cmd[1], c->torque_limit);
    if (c->use_f32) {
      float sf[8], uf[2], nf[8];
      for (i = 0; i < 8; ++i) {
        sf[i] = (float)s[i];
      }
      uf[0] = (float)u[0];
      uf[1] = (float)u[1];
      code = mk_est_predict_f32(sf, uf, (float)ts, nf);
      for (i = 0; i < 8; ++i) {
        next[i] = nf[i];
      }
    } else {
      code = mk_est_predict_f64(s, u, ts, next);
    }
    for (i = 0; i < 8 && code == MK_OK; ++i) {
      s[i] = next[i];
    }
  }
  return code;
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
    code = controller_step(c, z, z + 8, ref, u, dxc);
    if (code != MK_OK) {
      return code;
    }
    u[0] = clip(u[0], c->torque_limit);
    u[1] = clip(u[1], c->torque_limit);
  }
  code = plant_rate(c, z, u, t, dz);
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
    code = ext_rate(c, z, z + 8, ref, u, dxc);
    if (code != MK_OK) {
      return code;
    }
    u[0] = clip(u[0], c->torque_limit);
    u[1] = clip(u[1], c->torque_limit);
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
  if (c->extended < 0 || c->extended > 1 || (c->extended && ext_init(c, st->z + 8) != MK_OK)
      || (!c->extended && controller_init(c, st->z + 8) != MK_OK)) {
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
  code = see(c, st, z, k, meas);
  for (i = 0; i < 8; ++i) {
    seen[i] = meas[i];
  }
  if (code == MK_OK && c->predict && c->delay_samples > 0) {
    code = predict_ahead(c, st, meas);
  }
  if (code != MK_OK) {
    u[0] = u[1] = 0.0;
    return code;
  }
  if (c->extended) {
    code = ext_step(c, meas, xc, ref, c->h * c->substeps, cmd);
  } else {
    code = controller_step(c, meas, z + 8, ref, cmd, dxc);
  }
  if (code != MK_OK) {
    u[0] = u[1] = 0.0;
    for (i = 0; i < MK_SIM_NC; ++i) {
      dxc[i] = 0.0;
    }
    return code;
  }
  actuator(c, st, cmd, u);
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
      code = controller_rate(c, st->z, st->z + 8, r, u, dxc);
      u[0] = clip(u[0], c->torque_limit);
      u[1] = clip(u[1], c->torque_limit);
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
