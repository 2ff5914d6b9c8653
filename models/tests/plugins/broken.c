/*
 * A deliberately broken plug-in for the tests: compiled with one of
 *   -DWRONG_ABI, -DNO_EVALUATE, -DREJECT_SETTINGS, -DNULL_CHANNEL, -DFAIL_EVALUATE
 * it breaks the ABI of include/pisces_model.h in that way (FAIL_EVALUATE: status 7 when a < 0).
 * Otherwise the model y_i = a + b i / 2, i = 0..5 (the line of tests/data/line.toml).
 */
#include "pisces_model.h"

#include <stdio.h>
#include <stdlib.h>

struct pisces_model { int dummy; };
struct pisces_state { int calls; };

static struct pisces_model MODEL;

uint32_t pisces_abi_version(void) {
#ifdef WRONG_ABI
    return PISCES_ABI_VERSION + 41;
#else
    return PISCES_ABI_VERSION;
#endif
}

pisces_model *pisces_model_create(const char *settings, char *msg, size_t msg_len) {
#ifdef REJECT_SETTINGS
    snprintf(msg, msg_len, "unknown setting in `%s`", settings);
    return NULL;
#else
    (void)settings; (void)msg; (void)msg_len;
    return &MODEL;
#endif
}

size_t pisces_model_param_count(const pisces_model *m) { (void)m; return 2; }
const char *pisces_model_param_name(const pisces_model *m, size_t i) { (void)m; return i == 0 ? "a" : "b"; }
size_t pisces_model_output_count(const pisces_model *m) { (void)m; return 6; }
const char *pisces_model_channel_name(const pisces_model *m, size_t i) {
    (void)m; (void)i;
#ifdef NULL_CHANNEL
    return NULL;
#else
    return "y";
#endif
}

pisces_state *pisces_state_create(const pisces_model *m, char *msg, size_t msg_len) {
    (void)m; (void)msg; (void)msg_len;
    pisces_state *s = malloc(sizeof *s);
    if (s) s->calls = 0;
    return s;
}

#ifndef NO_EVALUATE
int32_t pisces_evaluate(const pisces_model *m, pisces_state *s, const double *p, size_t np, double *out, size_t n,
                        char *msg, size_t msg_len) {
    (void)m; (void)np;
    s->calls++;
#ifdef FAIL_EVALUATE
    if (p[0] < 0.0) {
        snprintf(msg, msg_len, "solver did not converge (call %d)", s->calls);
        return 7;
    }
#endif
    (void)msg; (void)msg_len;
    for (size_t i = 0; i < n; i++) out[i] = p[0] + p[1] * 0.5 * (double)i;
    return PISCES_OK;
}
#endif

void pisces_state_destroy(const pisces_model *m, pisces_state *s) { (void)m; free(s); }
void pisces_model_destroy(pisces_model *m) { (void)m; }
