/* The closed loop without Python, for instruction counts (mkrobot bench, callgrind):
 *   bench_loop PLANT STEPS [EXTENDED]   (PLANT 0: the controller's mk_dynamics_f64; 1:
 * mk_plant_paper with mc 10 % off; EXTENDED 1: the robust law with the extended law's observer,
 * 2: with integral action too, at their default settings). Narrow ellipse, robust law,
 * continuous mode, 1 ms RK4 steps. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "mk_sim.h"

int main(int argc, char **argv)
{
  static mk_sim_config c;
  static mk_sim_state st;
  const double params[11] = {0.254, 0.225, 0.12, 0.165, 0.035, 7.7, 0.5, 2.0, 0.05, 0.05, 9.81};
  const double s0[8] = {0.0, 0.0, -1.0, 1.0, 0.0, 0.05, 0.05, 0.0};
  const double gains[6] = {7.0, 20.0, 20.0, 7.0, 20.0, 20.0};
  const double w = 3.14159265358979323846 / 12.0;
  double *ref;
  long steps, i;
  if (argc != 3 && argc != 4) {
    fprintf(stderr, "usage: bench_loop PLANT STEPS [EXTENDED]\n");
    return 2;
  }
  steps = atol(argv[2]);
  ref = malloc(sizeof(double) * 8 * (size_t)(2 * steps + 1));
  if (!ref || steps < 1) {
    return 2;
  }
  for (i = 0; i < 2 * steps + 1; ++i) {
    double t = (double)i * 0.0005, cw = cos(w * t), sw = sin(w * t);
    double *r = ref + 8 * i;
    r[0] = cw / 60.0;
    r[1] = sw;
    r[2] = -w * sw / 60.0;
    r[3] = w * cw;
    r[4] = -w * w * cw / 60.0;
    r[5] = -w * w * sw;
    r[6] = w * w * w * sw / 60.0;
    r[7] = -w * w * w * cw;
  }
  c.n_steps = steps;
  c.record_every = 1;
  c.substeps = 1;
  c.plant = atoi(argv[1]);
  c.h = 1e-3;
  c.divergence_limit = 1e6;
  c.error_limit = 10.0;
  c.metrics_after = 10.0;
  c.torque_limit = INFINITY;
  c.torque_rate_limit = INFINITY;
  for (i = 0; i < 8; ++i) {
    c.s0[i] = s0[i];
  }
  for (i = 0; i < 6; ++i) {
    c.gains[i] = gains[i];
  }
  c.eps[0] = c.eps[1] = 0.01;
  if (argc == 4 && atoi(argv[3]) > 0) {
    /* the paper's cubic, times (s + 0.5176) with integral action; bandwidth 4 x 18.96 rad/s */
    const double quartic[4] = {3.622914170334787, 17.351183343813677, 30.351183343813677,
                               20.517559167190683};
    const double cubic[4] = {0.0, 7.0, 20.0, 20.0};
    c.extended = 1;
    for (i = 0; i < 8; ++i) {
      c.ext_gains[i] = atoi(argv[3]) == 2 ? quartic[i % 4] : cubic[i % 4];
    }
    c.ext_bandwidth[0] = c.ext_bandwidth[1] = 75.85952666247451;
    c.antiwindup_residual = 0.5;
  }
  for (i = 0; i < 11; ++i) {
    c.plant_params[i] = params[i];
  }
  if (mk_sim_start(&c, &st) != 0) {
    return 1;
  }
  mk_sim_advance(&c, &st, ref, steps, 0, 0, 0, 0, 0, 0, 0, 0);
  printf("%d %.17g\n", st.m.fail_code, st.m.max_error);
  free(ref);
  return 0;
}
