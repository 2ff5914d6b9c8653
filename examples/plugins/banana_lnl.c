/*
 * The banana log-likelihood as a Pisces log-likelihood plug-in (C ABI of
 * include/pisces_likelihood.h): the same ln L as the in-tree `[target] type = "banana"`
 * (models/src/toy/banana.rs), with the same floating-point operations in the same order,
 * so that a run with the same seed gives the same samples bit for bit:
 *
 *     ln L(x, y) = ln N(x; 0, a^2) + ln N(y - b (x^2 - a^2); 0, c^2)
 *
 * Parameters: x, y. Settings (a JSON object; missing keys take the defaults):
 *     {"a": 1, "b": 1, "c": 1}
 *
 * Build (no fused multiply-add, which would change the last bits on some CPUs):
 *     cc -O2 -ffp-contract=off -shared -fPIC -I include examples/plugins/banana_lnl.c \
 *        -o libbanana_lnl.so -lm
 */
#include "pisces_likelihood.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

struct pisces_likelihood {
    double a, b, c;
};

/* No working data: the state is a placeholder (a code with work arrays keeps them here). */
struct pisces_likelihood_state {
    int unused;
};

static const char *const PARAM_NAMES[2] = {"x", "y"};

/* The number after "key": in a flat JSON object; 1 if found. Enough for this example. */
static int setting(const char *json, const char *key, double *out) {
    char pattern[64];
    snprintf(pattern, sizeof pattern, "\"%s\"", key);
    const char *p = strstr(json, pattern);
    if (!p) return 0;
    p = strchr(p + strlen(pattern), ':');
    if (!p) return -1;
    char *end;
    double v = strtod(p + 1, &end);
    if (end == p + 1) return -1;
    *out = v;
    return 1;
}

/* ln N(x; mu, sd^2), as pisces_models::toy::ln_normal. */
static double ln_normal(double x, double mu, double sd) {
    double z = (x - mu) / sd;
    return -0.5 * z * z - log(sd) - 0.5 * log(2.0 * M_PI);
}

uint32_t pisces_likelihood_abi_version(void) { return PISCES_LIKELIHOOD_ABI_VERSION; }

pisces_likelihood *pisces_likelihood_create(const char *settings, char *msg, size_t msg_len) {
    double a = 1.0, b = 1.0, c = 1.0;
    const char *keys[3] = {"a", "b", "c"};
    double *vals[3] = {&a, &b, &c};
    for (int i = 0; i < 3; i++) {
        if (setting(settings ? settings : "", keys[i], vals[i]) < 0) {
            snprintf(msg, msg_len, "setting `%s`: not a number", keys[i]);
            return NULL;
        }
    }
    if (!(a > 0.0 && isfinite(a)) || !(c > 0.0 && isfinite(c)) || !isfinite(b)) {
        snprintf(msg, msg_len, "need finite a > 0, c > 0 and finite b, got a = %g, b = %g, c = %g", a, b, c);
        return NULL;
    }
    pisces_likelihood *lik = malloc(sizeof *lik);
    if (!lik) {
        snprintf(msg, msg_len, "out of memory");
        return NULL;
    }
    lik->a = a;
    lik->b = b;
    lik->c = c;
    return lik;
}

size_t pisces_likelihood_param_count(const pisces_likelihood *lik) {
    (void)lik;
    return 2;
}

const char *pisces_likelihood_param_name(const pisces_likelihood *lik, size_t i) {
    (void)lik;
    return i < 2 ? PARAM_NAMES[i] : NULL;
}

pisces_likelihood_state *pisces_likelihood_state_create(const pisces_likelihood *lik, char *msg, size_t msg_len) {
    (void)lik;
    pisces_likelihood_state *s = malloc(sizeof *s);
    if (!s) snprintf(msg, msg_len, "out of memory");
    return s;
}

int32_t pisces_ln_likelihood(const pisces_likelihood *lik, pisces_likelihood_state *state, const double *params,
                             size_t n_params, double *ln_l, char *msg, size_t msg_len) {
    (void)state;
    if (n_params != 2) {
        snprintf(msg, msg_len, "called with %zu parameters, expected 2", n_params);
        return PISCES_FAILED;
    }
    double x = params[0], y = params[1];
    *ln_l = ln_normal(x, 0.0, lik->a) + ln_normal(y - lik->b * (x * x - lik->a * lik->a), 0.0, lik->c);
    return PISCES_OK;
}

void pisces_likelihood_state_destroy(const pisces_likelihood *lik, pisces_likelihood_state *state) {
    (void)lik;
    free(state);
}

void pisces_likelihood_destroy(pisces_likelihood *lik) { free(lik); }
