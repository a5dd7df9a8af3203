/* The controller's side of the closed loop (mk_sim.c): the generated laws' steps, rates and
 * initial states in f64 or f32, the paper's laws (mk_control, or mk_controller for an output
 * with states of its own) and the extended law (mk_ext_*). Internal to the loop. */
#ifndef MK_SIM_CONTROLLER_H
#define MK_SIM_CONTROLLER_H

#include "mk_sim.h"

/* The paper's laws: u and the rate of the controller's state xc = (q, xi). */
int mk_sim_controller_step(const mk_sim_config *c, const double meas[8], const double *xc,
                           const double ref[8], double u[2], double *dxc);
/* The paper's laws' state at the start. */
int mk_sim_controller_init(const mk_sim_config *c, double xc[MK_SIM_NC]);
/* The extended law in continuous time: u and the rate of its state x. */
int mk_sim_ext_rate(const mk_sim_config *c, const double meas[8], const double x[MK_SIM_EXT],
                    const double ref[8], double u[2], double dx[MK_SIM_EXT]);
/* The extended law sampled: u, and x advanced by ts. */
int mk_sim_ext_step(const mk_sim_config *c, const double meas[8], double x[MK_SIM_EXT],
                    const double ref[8], double ts, double u[2]);
/* The extended law's state at the start. */
int mk_sim_ext_init(const mk_sim_config *c, double x[MK_SIM_EXT]);
/* The controller in continuous time: u and the rate of its state xc. */
int mk_sim_controller_rate(const mk_sim_config *c, const double meas[8], const double *xc,
                           const double ref[8], double u[2], double *dxc);

#endif /* MK_SIM_CONTROLLER_H */
