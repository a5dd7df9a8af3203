/* A user's program around the generated controller, for the build-integration tests: one
 * control step of the robust law (f32) at the paper's start, then one with a NaN in the
 * state, which must come back as MK_ERR_NONFINITE_INPUT with zeroed outputs. Prints integers
 * only (no float printf on newlib-nano); returns 0 when both behave. */
#include <math.h>
#include <stdio.h>

#include "mk_controller.h"

int main(void)
{
  float s[8] = {0.0f, 0.0f, -1.0f, 1.0f, 0.0f, 0.05f, 0.05f, 0.0f};
  const float ref[8] = {0.05f, 0.0f, 0.0f, 0.2618f, -0.0034f, 0.0f, 0.0f, -0.0179f};
  const float gains[6] = {7.0f, 20.0f, 20.0f, 7.0f, 20.0f, 20.0f};
  const float eps[2] = {0.01f, 0.01f};
  float u[2], qdot;
  int code = mk_control_f32(s, 0.0f, ref, gains, eps, u, &qdot);
  if (code != MK_OK) {
    printf("mk_control_f32: error %d\n", code);
    return 1;
  }
  printf("u_mNm=%ld,%ld qdot_mm_s3=%ld\n", (long)lroundf(1000.0f * u[0]),
         (long)lroundf(1000.0f * u[1]), (long)lroundf(1000.0f * qdot));
  s[4] = NAN;
  code = mk_control_f32(s, 0.0f, ref, gains, eps, u, &qdot);
  printf("nan_state_code=%d\n", code);
  return code == MK_ERR_NONFINITE_INPUT && u[0] == 0.0f && u[1] == 0.0f && qdot == 0.0f ? 0 : 2;
}
