/* The simulated sensors (see mk_sensors.h). */
#include <math.h>

#include "mk_plant.h"
#include "mk_sensors.h"

#define MK_TWO_PI 6.283185307179586

/* A reading of an axis: clipped at +-full_scale, then rounded to the resolution. */
static double part_reading(double x, double full_scale, double resolution)
{
  if (x > full_scale) {
    x = full_scale;
  } else if (x < -full_scale) {
    x = -full_scale;
  }
  if (resolution > 0.0) {
    x = floor(x / resolution + 0.5) * resolution;
  }
  return x;
}

void mk_sensors_read(const mk_sensor_config *c, double walk[3], mk_rng *rng, const double s[8],
                     const double eta_dot[3], double counts[2], double gyro[3], double acc[3])
{
  double ideal[6];
  int i;
  mk_plant_imu(s, eta_dot, c->imu_geometry, ideal);
  for (i = 0; i < 2; ++i) {
    counts[i] = floor(s[2 + i] * c->counts_per_turn / MK_TWO_PI);
  }
  for (i = 0; i < 3; ++i) {
    double g = ideal[i] + c->gyro_bias[i] + walk[i];
    double a = ideal[3 + i] + c->acc_bias[i];
    if (c->gyro_std > 0.0) {
      g += c->gyro_std * mk_rng_normal(rng);
    }
    if (c->acc_std > 0.0) {
      a += c->acc_std * mk_rng_normal(rng);
    }
    gyro[i] = part_reading(g, c->gyro_full_scale, c->gyro_resolution);
    acc[i] = part_reading(a, c->acc_full_scale, c->acc_resolution);
  }
  if (c->gyro_walk_std > 0.0) {
    for (i = 0; i < 3; ++i) {
      walk[i] += c->gyro_walk_std * mk_rng_normal(rng);
    }
  }
}
