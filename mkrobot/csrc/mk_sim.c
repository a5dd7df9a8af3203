/* Closed-loop simulation of the MK robot through the generated C API (host only). */
#include "mk_controller.h"

int mk_sim_version(void);

int mk_sim_version(void)
{
  return 1;
}
