/* ddt_params_id.c: which parameters this build carries. */
#include "ddtrack.h"

#include "ddtrack_fixed_params.h"

const char *ddt_params_sha256(void)
{
    return DDT_PARAMS_SHA256;
}
