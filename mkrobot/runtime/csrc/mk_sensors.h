/* The simulated robot's sensors (host only; docs/sensors.md): wheel encoders and a body IMU
 * read once per controller sample from the plant's true state and its rate. Every reading
 * is what a real part would give: the IMU's ideal reading (mk_plant_imu), plus a constant
 * bias, the gyro's bias random walk and white noise, clipped at the full scale and rounded
 * to the resolution; the encoders' whole counts floor(phi_i N / (2 pi)). */
#ifndef MK_SENSORS_H
#define MK_SENSORS_H

#include <stdint.h>

#include "mk_random.h"

typedef struct mk_sensor_config {
  double counts_per_turn;   /* N of each wheel's encoder */
  double imu_geometry[7];   /* the plant's R, d [m], g [m/s^2], swing sign, IMU position [m] */
  double gyro_std;          /* white noise per reading [rad/s] */
  double gyro_bias[3];      /* constant bias [rad/s] */
  double gyro_walk_std;     /* the bias's random walk per sample [rad/s] */
  double gyro_full_scale;   /* [rad/s]; +inf: none */
  double gyro_resolution;   /* [rad/s]; 0: none */
  double acc_std;           /* white noise per reading [m/s^2] */
  double acc_bias[3];       /* constant bias [m/s^2] */
  double acc_full_scale;    /* [m/s^2]; +inf: none */
  double acc_resolution;    /* [m/s^2]; 0: none */
} mk_sensor_config;

/* Read every sensor at the true state s[8] with the velocity rates eta_dot[3]; walk[3] is
 * the gyro bias's random-walk part so far (advanced by one sample here), rng the noise
 * stream. Out: counts[2] (whole numbers, as doubles), gyro[3] [rad/s], acc[3] [m/s^2]. */
void mk_sensors_read(const mk_sensor_config *c, double walk[3], mk_rng *rng, const double s[8],
                     const double eta_dot[3], double counts[2], double gyro[3], double acc[3]);

#endif /* MK_SENSORS_H */
