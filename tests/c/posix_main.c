/* A gnu99 POSIX program (clock_gettime, which -std=c99 hides) that times the generated
 * controller: the Make fragment must not force its own -std=c99 onto this file. */
#include <stdio.h>
#include <time.h>

#include "mk_controller.h"

int main(void)
{
  const double s[8] = {0.0, 0.0, -1.0, 1.0, 0.0, 0.05, 0.05, 0.0};
  const double ref[8] = {0.05, 0.0, 0.0, 0.2618, -0.0034, 0.0, 0.0, -0.0179};
  const double gains[6] = {7.0, 20.0, 20.0, 7.0, 20.0, 20.0};
  const double eps[2] = {0.01, 0.01};
  double u[2], qdot, elapsed;
  struct timespec start, end;
  int i, code = MK_OK;
  clock_gettime(CLOCK_MONOTONIC, &start);
  for (i = 0; i < 1000 && code == MK_OK; ++i) {
    code = mk_control_f64(s, 0.0, ref, gains, eps, u, &qdot);
  }
  clock_gettime(CLOCK_MONOTONIC, &end);
  elapsed = (double)(end.tv_sec - start.tv_sec) + 1e-9 * (double)(end.tv_nsec - start.tv_nsec);
  printf("code=%d calls=%d seconds=%.6f u=%.6f,%.6f\n", code, i, elapsed, u[0], u[1]);
  return code;
}
