/* Calls every API function on seeded pseudo-random and invalid inputs; for sanitizer runs.
 * Exits non-zero when an error path leaves a non-zero output. */
#include <math.h>
#include <stdio.h>

#include "mk_controller.h"

static unsigned long long state = 12345u;

static double uniform(double lo, double hi)
{
  state = state * 6364136223846793005ull + 1442695040888963407ull;
  return lo + (hi - lo) * (double)(state >> 11) / 9007199254740992.0;
}

int main(void)
{
  double s[8], ref[8], u[2], g[2], D[4], sdot[8], qdot, q;
  const double gains[6] = {7, 20, 20, 7, 20, 20};
  const double robust[2] = {0.01, 0.01}, original[2] = {0, 0}, bad[2] = {-1, 0.01};
  float sf[8], reff[8], uf[2], gf[2], Df[4], sdotf[8], qdotf;
  const float gainsf[6] = {7, 20, 20, 7, 20, 20}, robustf[2] = {0.01f, 0.01f};
  int i, k, failures = 0;
  for (k = 0; k < 2000; ++k) {
    for (i = 0; i < 8; ++i) {
      s[i] = uniform(-3, 3);
      ref[i] = uniform(-1, 1);
      sf[i] = (float)s[i];
      reff[i] = (float)ref[i];
    }
    q = uniform(-5, 5);
    if (k % 7 == 0) {
      s[k % 8] = (k % 2) ? NAN : INFINITY;
    }
    mk_control_f64(s, q, ref, gains, (k % 3) ? robust : original, u, &qdot);
    mk_decoupling_f64(s, q, g, D);
    mk_dynamics_f64(s, u, sdot);
    if (k % 7 != 0 && (mk_control_f64(s, q, ref, gains, bad, u, &qdot) != MK_ERR_INVALID_EPS
                       || u[0] != 0 || u[1] != 0 || qdot != 0)) {
      failures++;
    }
    mk_control_f32(sf, (float)q, reff, gainsf, robustf, uf, &qdotf);
    mk_decoupling_f32(sf, (float)q, gf, Df);
    mk_dynamics_f32(sf, uf, sdotf);
  }
  if (mk_control_f64(0, q, ref, gains, robust, u, &qdot) != MK_ERR_NULL) {
    failures++;
  }
  printf("failures=%d\n", failures);
  return failures != 0;
}
