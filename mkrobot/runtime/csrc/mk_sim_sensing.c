/* The sensing side of the closed loop (see mk_sim_sensing.h). */
#include <float.h>
#include <math.h>
#include <string.h>

#include "mk_controller.h"
#include "mk_sensors.h"
#include "mk_sim.h"
#include "mk_sim_sensing.h"

#define MK_TWO_PI 6.283185307179586

/* ---- actuator and sensor -------------------------------------------------------------- */

double mk_sim_clip(double x, double limit)
{
  return x > limit ? limit : (x < -limit ? -limit : x);
}

/* The torque applied for this sample from the command computed now: delayed by
 * delay_samples (zero torque until the first command arrives), rate limited, saturated. */
void mk_sim_actuator(const mk_sim_config *c, mk_sim_state *st, const double cmd[2],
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
      out[i] = st->u_prev[i] + mk_sim_clip(out[i] - st->u_prev[i], c->torque_rate_limit * sample_time);
    }
  }
  for (i = 0; i < 2; ++i) {
    out[i] = mk_sim_clip(out[i], c->torque_limit);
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
int mk_sim_see(const mk_sim_config *c, mk_sim_state *st, const double z[MK_SIM_Z], int64_t k,
               double meas[8])
{
  double sdot[8];
  int i, code;
  if (!c->sensors) {
    measure(c, st, z, meas);
    return MK_OK;
  }
  /* the accelerometer feels the torque acting just before the sample */
  code = mk_sim_plant_rate(c, z, st->u_prev, (double)k * c->h * (double)c->substeps, sdot);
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
int mk_sim_predict_ahead(const mk_sim_config *c, const mk_sim_state *st, double s[8])
{
  int i, j, code = MK_OK;
  double ts = c->h * c->substeps;
  for (j = 0; j < c->delay_samples && code == MK_OK; ++j) {
    const double *cmd = st->fifo[(st->fifo_head + j) % c->delay_samples];
    double u[2], next[8];
    u[0] = mk_sim_clip(cmd[0], c->torque_limit);
    u[1] = mk_sim_clip(cmd[1], c->torque_limit);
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

