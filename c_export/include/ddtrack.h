/* ddtrack.h: the whole fixed-point firmware API. */
#ifndef DDTRACK_H
#define DDTRACK_H

#include "ddt_flc.h"
#include "ddt_lqg.h"
#include "ddt_lqi.h"
#include "ddt_lqr.h"
#include "ddt_outer.h"
#include "ddt_pid.h"
#include "ddt_refgen.h"
#include "ddt_tracker.h"
#include "ddt_types.h"

/* SHA-256 of the parameter record the generated headers were built from (hex, NUL-terminated). */
const char *ddt_params_sha256(void);

#endif /* DDTRACK_H */
