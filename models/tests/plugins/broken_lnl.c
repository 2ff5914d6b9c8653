/*
 * A deliberately broken log-likelihood plug-in for the tests: compiled with one of
 *   -DWRONG_ABI, -DNO_LN_LIKELIHOOD, -DREJECT_SETTINGS, -DFAIL_EVALUATE, -DNAN_VALUE
 * it breaks the ABI of include/pisces_likelihood.h in that way (FAIL_EVALUATE: status 7
 * when x < 0; NAN_VALUE: ln L = NaN when x < 0). Otherwise ln L = -(x^2 + y^2)/2, a standard
 * normal in the parameters x and y.
 */
#include "pisces_likelihood.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>

struct pisces_likelihood { int dummy; };
struct pisces_likelihood_state { int calls; };

static struct pisces_likelihood LIK;

uint32_t pisces_likelihood_abi_version(void) {
#ifdef WRONG_ABI
    return PISCES_LIKELIHOOD_ABI_VERSION + 41;
#else
    return PISCES_LIKELIHOOD_ABI_VERSION;
#endif
}

pisces_likelihood *pisces_likelihood_create(const char *settings, char *msg, size_t msg_len) {
#ifdef REJECT_SETTINGS
    snprintf(msg, msg_len, "unknown setting in `%s`", settings);
    return NULL;
#else
    (void)settings; (void)msg; (void)msg_len;
    return &LIK;
#endif
}

size_t pisces_likelihood_param_count(const pisces_likelihood *l) { (void)l; return 2; }
const char *pisces_likelihood_param_name(const pisces_likelihood *l, size_t i) { (void)l; return i == 0 ? "x" : "y"; }

pisces_likelihood_state *pisces_likelihood_state_create(const pisces_likelihood *l, char *msg, size_t msg_len) {
    (void)l; (void)msg; (void)msg_len;
    pisces_likelihood_state *s = malloc(sizeof *s);
    if (s) s->calls = 0;
    return s;
}

#ifndef NO_LN_LIKELIHOOD
int32_t pisces_ln_likelihood(const pisces_likelihood *l, pisces_likelihood_state *s, const double *p, size_t np,
                             double *ln_l, char *msg, size_t msg_len) {
    (void)l; (void)np; (void)msg; (void)msg_len;
    s->calls++;
#ifdef FAIL_EVALUATE
    if (p[0] < 0.0) {
        snprintf(msg, msg_len, "solver did not converge (call %d)", s->calls);
        return 7;
    }
#endif
#ifdef NAN_VALUE
    if (p[0] < 0.0) {
        *ln_l = NAN;
        return PISCES_OK;
    }
#endif
    *ln_l = -0.5 * (p[0] * p[0] + p[1] * p[1]);
    return PISCES_OK;
}
#endif

void pisces_likelihood_state_destroy(const pisces_likelihood *l, pisces_likelihood_state *s) { (void)l; free(s); }
void pisces_likelihood_destroy(pisces_likelihood *l) { (void)l; }
