/* The controller's side of the closed loop (see mk_sim_controller.h). */
#include <float.h>
#include <math.h>
#include <string.h>

#include "mk_controller.h"
#include "mk_sim.h"
#include "mk_sim_controller.h"

/* ---- controller step ---------------------------------------------------------------- */

#if MK_SIM_OWN
/* The paper's laws for an output with states of its own (mk_controller_rate): u and the
 * rate of the controller's state xc = (q, xi). */
int mk_sim_controller_step(const mk_sim_config *c, const double meas[8], const double *xc,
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
int mk_sim_controller_init(const mk_sim_config *c, double xc[MK_SIM_NC])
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
int mk_sim_controller_step(const mk_sim_config *c, const double meas[8], const double *xc,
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

int mk_sim_controller_init(const mk_sim_config *c, double xc[MK_SIM_NC])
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
int mk_sim_ext_rate(const mk_sim_config *c, const double meas[8], const double x[MK_SIM_EXT],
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
int mk_sim_ext_step(const mk_sim_config *c, const double meas[8], double x[MK_SIM_EXT],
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
int mk_sim_ext_init(const mk_sim_config *c, double x[MK_SIM_EXT])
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
int mk_sim_controller_rate(const mk_sim_config *c, const double meas[8], const double *xc,
                           const double ref[8], double u[2], double *dxc)
{
  if (c->extended) {
    return mk_sim_ext_rate(c, meas, xc, ref, u, dxc);
  }
  return mk_sim_controller_step(c, meas, xc, ref, u, dxc);
}

