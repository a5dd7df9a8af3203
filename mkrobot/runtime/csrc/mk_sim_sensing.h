/* The sensing side of the closed loop (mk_sim.c): the actuator between the command and the
 * plant, what the controller sees of the state (noise and encoder rounding, or the simulated
 * sensors through the state estimator), and the predictor over a delay. Internal to the
 * loop. */
#ifndef MK_SIM_SENSING_H
#define MK_SIM_SENSING_H

#include <stdint.h>

#include "mk_sim.h"

/* x clipped to [-limit, limit]. */
double mk_sim_clip(double x, double limit);
/* The torque applied for this sample from the command computed now: delayed by
 * delay_samples, rate limited, saturated. */
void mk_sim_actuator(const mk_sim_config *c, mk_sim_state *st, const double cmd[2],
                     double out[2]);
/* What the controller sees at sample k of the loop's state z: meas[8]. */
int mk_sim_see(const mk_sim_config *c, mk_sim_state *st, const double z[MK_SIM_Z], int64_t k,
               double meas[8]);
/* The state predicted through the commands in flight (the model, RK4 per sample). */
int mk_sim_predict_ahead(const mk_sim_config *c, const mk_sim_state *st, double s[8]);
/* The plant's state rate (mk_sim.c), which the predictor integrates. */
int mk_sim_plant_rate(const mk_sim_config *c, const double s[8], const double u[2], double t,
                      double sdot[8]);

#endif /* MK_SIM_SENSING_H */
