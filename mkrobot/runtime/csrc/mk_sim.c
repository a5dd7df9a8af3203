/* Closed-loop simulation of the MK robot through the generated C API (host only).
 *
 * The plant is integrated in double with mk_dynamics_f64 by classical RK4. The controller
 * (mk_control_f64 or mk_control_f32) is evaluated either inside every RK4 stage
 * (continuous mode), or once per sample with u held and q advanced by Euler (sampled mode,
 * as firmware would).
 */
#include <math.h>

#include "mk_controller.h"

#define MK_SIM_DIVERGED 100

int mk_sim_run(int use_f32, int sampled, const double *ref_table, int n_steps, double h,
               int substeps, const double s0[8], double q0, const double gains[6],
               const double eps[2], double limit, double *s_out, double *q_out, double *u_out,
               int *fail_code);

static int control(int use_f32, const double z[9], const double ref[8], const double gains[6],
                   const double eps[2], double u[2], double *qdot)
{
  int i, code;
  if (use_f32) {
    float sf[8], reff[8], gainsf[6], epsf[2], uf[2], qdf;
    for (i = 0; i < 8; ++i) {
      sf[i] = (float)z[i];
      reff[i] = (float)ref[i];
    }
    for (i = 0; i < 6; ++i) {
      gainsf[i] = (float)gains[i];
    }
    epsf[0] = (float)eps[0];
    epsf[1] = (float)eps[1];
    code = mk_control_f32(sf, (float)z[8], reff, gainsf, epsf, uf, &qdf);
    u[0] = uf[0];
    u[1] = uf[1];
    *qdot = qdf;
    return code;
  }
  return mk_control_f64(z, z[8], ref, gains, eps, u, qdot);
}

/* Rate of z = (s, q): with the controller when u_held is NULL, else with u_held and qdot 0. */
static int rate(int use_f32, const double z[9], const double ref[8], const double gains[6],
                const double eps[2], const double *u_held, double dz[9], double u[2])
{
  int code;
  double qdot = 0.0;
  if (u_held) {
    u[0] = u_held[0];
    u[1] = u_held[1];
  } else {
    code = control(use_f32, z, ref, gains, eps, u, &qdot);
    if (code != MK_OK) {
      return code;
    }
  }
  code = mk_dynamics_f64(z, u, dz);
  dz[8] = qdot;
  return code;
}

static int rk4(int use_f32, double z[9], const double *ref0, const double *ref_mid,
               const double *ref1, const double gains[6], const double eps[2],
               const double *u_held, double h, double u0[2])
{
  double k1[9], k2[9], k3[9], k4[9], tmp[9], u[2];
  int i, code;
  code = rate(use_f32, z, ref0, gains, eps, u_held, k1, u0);
  if (code != MK_OK) {
    return code;
  }
  for (i = 0; i < 9; ++i) {
    tmp[i] = z[i] + 0.5 * h * k1[i];
  }
  if ((code = rate(use_f32, tmp, ref_mid, gains, eps, u_held, k2, u)) != MK_OK) {
    return code;
  }
  for (i = 0; i < 9; ++i) {
    tmp[i] = z[i] + 0.5 * h * k2[i];
  }
  if ((code = rate(use_f32, tmp, ref_mid, gains, eps, u_held, k3, u)) != MK_OK) {
    return code;
  }
  for (i = 0; i < 9; ++i) {
    tmp[i] = z[i] + h * k3[i];
  }
  if ((code = rate(use_f32, tmp, ref1, gains, eps, u_held, k4, u)) != MK_OK) {
    return code;
  }
  for (i = 0; i < 9; ++i) {
    z[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
  }
  return MK_OK;
}

static int bounded(const double z[9], double limit)
{
  int i;
  for (i = 0; i < 9; ++i) {
    if (!(fabs(z[i]) <= limit)) {
      return 0;
    }
  }
  return 1;
}

static void store(double *s_out, double *q_out, int row, const double z[9])
{
  int i;
  for (i = 0; i < 8; ++i) {
    s_out[8 * row + i] = z[i];
  }
  q_out[row] = z[8];
}

/* Runs n_steps steps; returns the number of rows written to s_out (8 each), q_out, u_out (2).
 * Continuous mode: ref_table holds 2 n_steps + 1 rows at t0 + k h / 2; step h.
 * Sampled mode: ref_table holds n_steps + 1 rows at the sample times; each sample holds u
 * for `substeps` RK4 steps of h and advances q by Euler. *fail_code: 0, an MK_ERR_* code,
 * or MK_SIM_DIVERGED (non-finite or |z_i| > limit). */
int mk_sim_run(int use_f32, int sampled, const double *ref_table, int n_steps, double h,
               int substeps, const double s0[8], double q0, const double gains[6],
               const double eps[2], double limit, double *s_out, double *q_out, double *u_out,
               int *fail_code)
{
  double z[9], u[2], qdot;
  int i, k, j, code;
  for (i = 0; i < 8; ++i) {
    z[i] = s0[i];
  }
  z[8] = q0;
  *fail_code = MK_OK;
  for (k = 0; k < n_steps; ++k) {
    store(s_out, q_out, k, z);
    if (sampled) {
      const double *ref = ref_table + 8 * k;
      code = control(use_f32, z, ref, gains, eps, u, &qdot);
      u_out[2 * k] = u[0];
      u_out[2 * k + 1] = u[1];
      for (j = 0; j < substeps && code == MK_OK; ++j) {
        double unused[2];
        code = rk4(use_f32, z, ref, ref, ref, gains, eps, u, h, unused);
      }
      z[8] += h * substeps * qdot;
    } else {
      const double *ref = ref_table + 16 * k;
      code = rk4(use_f32, z, ref, ref + 8, ref + 16, gains, eps, 0, h, u);
      u_out[2 * k] = u[0];
      u_out[2 * k + 1] = u[1];
    }
    if (code != MK_OK) {
      *fail_code = code;
      return k + 1;
    }
    if (!bounded(z, limit)) {
      *fail_code = MK_SIM_DIVERGED;
      return k + 1;
    }
  }
  store(s_out, q_out, n_steps, z);
  code = control(use_f32, z, ref_table + (sampled ? 8 : 16) * n_steps, gains, eps, u, &qdot);
  u_out[2 * n_steps] = u[0];
  u_out[2 * n_steps + 1] = u[1];
  if (code != MK_OK) {
    *fail_code = code;
  }
  return n_steps + 1;
}
