/* The closed-loop simulator of mkrobot (host only): the plant integrated by classical RK4 in
 * double, the generated controller (f64 or f32) in the loop, and the conditions of a real
 * robot between them (actuator limits, measurement noise and quantization, sampling with
 * delay, disturbance torques). Every metric of a run is computed here, so rows are copied
 * out only when asked.
 *
 * A run is started by mk_sim_start and advanced in chunks by mk_sim_advance (so a run of
 * any length needs memory only for one chunk of the reference); it is deterministic: the
 * same configuration gives the same result, whatever the chunking. */
#ifndef MK_SIM_H
#define MK_SIM_H

#include <stddef.h>
#include <stdint.h>

#include "mk_controller.h"
#include "mk_random.h"
#include "mk_sensors.h"

#define MK_SIM_DIVERGED 100        /* non-finite state, or |s_i| or |q| above divergence_limit */
#define MK_SIM_LOST_TRACK 101      /* tracking error above error_limit (or not finite) */
#define MK_SIM_PLANT_NONFINITE 102 /* the plant's rate is not finite */
#define MK_SIM_BAD_CONFIG 103      /* a configuration the loop cannot run (see mk_sim_start) */
#define MK_SIM_MAX_DELAY 64        /* samples */
#define MK_SIM_MAX_PLANT_PARAMS 32
#define MK_SIM_RAW 8               /* a row of raw readings: counts[2], gyro[3], acc[3] */
/* The tracked output's own controller states (mk_controller_state: xi), after q; none for
 * the axle, whose header does not define MK_CONTROLLER_STATE_SIZE. */
#ifdef MK_CONTROLLER_STATE_SIZE
#define MK_SIM_OWN (MK_CONTROLLER_STATE_SIZE - 1)
#else
#define MK_SIM_OWN 0
#endif
#define MK_SIM_NC (1 + MK_SIM_OWN)       /* the paper's laws' state: q, then the output's own */
#define MK_SIM_EXT (13 + MK_SIM_OWN)     /* the extended law's state (mk_ext_state) */
#define MK_SIM_Z (8 + MK_SIM_EXT)  /* s, then the controller's state: q (and xi), or the extended law's */

typedef struct mk_sim_config {
  int64_t n_steps;          /* continuous: RK4 steps of h; sampled: samples of h * substeps */
  int64_t record_every;     /* write every k-th row (and the last); >= 1 */
  int32_t use_f32;          /* controller precision: 0 f64, 1 f32 */
  int32_t sampled;          /* 0: controller in every RK4 stage; 1: once per sample, u held */
  int32_t substeps;         /* RK4 steps per sample (sampled), else 1 */
  int32_t plant;            /* 0: the controller's mk_dynamics_f64; 1: mk_plant_paper(p, w) */
  int32_t delay_samples;    /* torque applied K samples after its measurement (sampled) */
  int32_t encoder_counts;   /* per revolution on phi1, phi2 (sampled); 0: none */
  double h;                 /* RK4 step [s] */
  double divergence_limit;  /* on every |s_i| and |q| */
  double error_limit;       /* on the tracking error [m] */
  double metrics_after;     /* *_after metrics use rows with t > this [s] */
  double torque_limit;      /* |u_i| <= this [N m]; +inf: none */
  double torque_rate_limit; /* |u_i(k) - u_i(k-1)| <= this * Ts [N m/s] (sampled); +inf: none */
  double noise_std[3];      /* Gaussian on (x, y) [m], (phi1, phi2, alpha) [rad], eta [m/s] */
  uint64_t noise_seed;
  double disturbance[3];    /* torque on the body, on wheel 1, on wheel 2 (against the ground) [N m] */
  double disturbance_start; /* the disturbance acts for t >= this [s] */
  double q0;                /* controller state q(0) */
  double s0[8];             /* plant state s(0) */
  double gains[6];
  double eps[2];
  double plant_params[MK_SIM_MAX_PLANT_PARAMS];
  int32_t extended;         /* 0: mk_control; 1: the extended law (mk_ext_rate / mk_ext_step) */
  int32_t pad;
  double ext_gains[8];      /* the extended law's config (mk_ext_config): gains, bandwidths, */
  double ext_bandwidth[2];  /* residual; eps and torque_limit as above */
  double antiwindup_residual;
  int32_t sensors;          /* sampled: 0, the controller measures the state (noise_std,
                               encoder_counts); 1, it reads the encoders and the IMU of
                               sensor and sees the estimator's state (mk_est_*) */
  int32_t predict;          /* sampled: 1, the command is computed at the state predicted
                               through the delay_samples commands in flight (mk_est_predict) */
  mk_sensor_config sensor;  /* the sensors (sensors = 1) */
  double est_gains[72];     /* the estimator's mk_est_config: gains (9 x 8, row-major), */
  double est_imu_position[3]; /* the IMU's position it assumes [m] (counts: sensor's) */
} mk_sim_config;

typedef struct mk_sim_metrics {
  int64_t last_index;       /* step (or sample) index of the last row */
  int64_t rows;             /* rows written */
  int64_t rows_after;       /* rows with t > metrics_after */
  int32_t fail_code;        /* 0, an MK_ERR_* code of the controller, or MK_SIM_* */
  int32_t finished;         /* 1 once the run has ended (completed or failed) */
  double t_last;            /* time of the last row [s] */
  double final_error;       /* tracking error |(x, y) - (x_d, y_d)| of the last row [m] */
  double max_error;
  double max_error_after;
  double sum_sq_error_after;
  double peak_torque;       /* max |u_i| applied [N m] */
  double max_abs_alpha;     /* [rad] */
  double min_abs_eta123;    /* [m/s] */
  double sum_sq_torque;     /* sum over rows of u1^2 + u2^2 [N^2 m^2]: RMS torque
                               sqrt(sum / (2 (last_index + 1))) */
} mk_sim_metrics;

typedef struct mk_sim_state {
  double z[MK_SIM_Z];       /* s and the controller's state (q, or mk_ext_state's) */
  double u_prev[2];         /* actuator output of the last sample */
  double fifo[MK_SIM_MAX_DELAY][2];
  int32_t fifo_head;
  int32_t pad;
  int64_t k;                /* index of the next step (or sample) */
  mk_rng rng;
  mk_sim_metrics m;
  double est[MK_EST_STATE_SIZE]; /* the estimator's state (sensors = 1) */
  double walk[3];           /* the gyro bias's random walk so far [rad/s] */
  double raw[MK_SIM_RAW];   /* the last raw readings */
} mk_sim_state;

/* sizeof of the config (0), metrics (1) and state (2): lets a caller check its layout. */
size_t mk_sim_sizeof(int which);

/* Validate c and reset st; MK_OK or MK_SIM_BAD_CONFIG. */
int mk_sim_start(const mk_sim_config *c, mk_sim_state *st);

/* Advance st by up to `count` steps (or samples) from st->k, with ref holding the reference
 * rows of those steps and the next one: continuous 2 count + 1 rows (t_k + j h / 2), sampled
 * count + 1 rows (the sample times); 8 numbers each. When the run reaches n_steps, the last
 * row is written too. Rows go to k_out (index), s_out (8), q_out, u_out (2), xi_out (the
 * output's own states, mk_sim_own_states() per row), raw_out (MK_SIM_RAW: the raw readings
 * of the row's sample, sensors = 1; zero otherwise) and seen_out (8: the state the
 * controller saw, measured or estimated, before any prediction), each NULL or with room
 * for `capacity` rows from its start. Returns the rows written by this call. */
int64_t mk_sim_advance(const mk_sim_config *c, mk_sim_state *st, const double *ref,
                       int64_t count, int64_t *k_out, double *s_out, double *q_out,
                       double *u_out, double *xi_out, double *raw_out, double *seen_out,
                       int64_t capacity);

/* The tracked output's own controller states of this build (0 for the axle). */
int mk_sim_own_states(void);

/* A copy of the metrics so far. */
void mk_sim_read(const mk_sim_state *st, mk_sim_metrics *m);

#endif /* MK_SIM_H */
