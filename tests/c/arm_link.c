/* A minimal Cortex-M4F program that references the whole f32 API, so the linked image
 * shows every routine the API pulls in. */
#include "mk_controller.h"

volatile float sink;

int main(void)
{
  float s[8] = {0, 0, -1, 1, 0, 0.05f, 0.05f, 0}, ref[8] = {0}, u[2], g[2], D[4], sdot[8], qdot;
  const float gains[6] = {7, 20, 20, 7, 20, 20}, eps[2] = {0.01f, 0.01f};
  int code = mk_control_f32(s, sink, ref, gains, eps, u, &qdot);
  code += mk_decoupling_f32(s, sink, g, D);
  code += mk_dynamics_f32(s, u, sdot);
  sink = u[0] + u[1] + qdot + g[0] + D[3] + sdot[5];
  return code;
}
