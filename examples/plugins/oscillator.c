/*
 * A damped harmonic oscillator as a Pisces plug-in (C ABI of include/pisces_model.h).
 *
 *     x'' + 2 zeta omega x' + omega^2 x = 0,   x(0) = x0, x'(0) = v0
 *
 * Parameters: omega (natural angular frequency, > 0) and zeta (damping ratio, >= 0).
 * Outputs: x(t_k) at t_k = k t_final / n_obs, k = 1 .. n_obs, channel "x", integrated with
 * classical Runge-Kutta (steps_per_obs steps per observation) in a per-thread state.
 *
 * Settings (a JSON object; missing keys take the defaults):
 *     {"t_final": 10, "n_obs": 40, "x0": 1, "v0": 0, "steps_per_obs": 50}
 *
 * Build: cc -O2 -shared -fPIC -I include examples/plugins/oscillator.c -o liboscillator.so -lm
 */
#include "pisces_model.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

struct pisces_model {
    double t_final, x0, v0;
    size_t n_obs, steps_per_obs;
};

struct pisces_state {
    double *trajectory; /* scratch: x at every observation (n_obs values) */
    size_t n;
};

static const char *const PARAM_NAMES[2] = {"omega", "zeta"};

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

uint32_t pisces_abi_version(void) { return PISCES_ABI_VERSION; }

pisces_model *pisces_model_create(const char *settings, char *msg, size_t msg_len) {
    double t_final = 10.0, n_obs = 40.0, x0 = 1.0, v0 = 0.0, steps = 50.0;
    const char *keys[5] = {"t_final", "n_obs", "x0", "v0", "steps_per_obs"};
    double *vals[5] = {&t_final, &n_obs, &x0, &v0, &steps};
    for (int i = 0; i < 5; i++) {
        if (setting(settings ? settings : "", keys[i], vals[i]) < 0) {
            snprintf(msg, msg_len, "setting `%s`: not a number", keys[i]);
            return NULL;
        }
    }
    if (!(t_final > 0.0) || !isfinite(t_final)) {
        snprintf(msg, msg_len, "setting `t_final` must be > 0, got %g", t_final);
        return NULL;
    }
    if (!(n_obs >= 1.0 && n_obs <= 1e6 && n_obs == floor(n_obs))) {
        snprintf(msg, msg_len, "setting `n_obs` must be a whole number in [1, 1e6], got %g", n_obs);
        return NULL;
    }
    if (!(steps >= 1.0 && steps <= 1e6 && steps == floor(steps))) {
        snprintf(msg, msg_len, "setting `steps_per_obs` must be a whole number in [1, 1e6], got %g", steps);
        return NULL;
    }
    pisces_model *m = malloc(sizeof *m);
    if (!m) {
        snprintf(msg, msg_len, "out of memory");
        return NULL;
    }
    m->t_final = t_final;
    m->n_obs = (size_t)n_obs;
    m->x0 = x0;
    m->v0 = v0;
    m->steps_per_obs = (size_t)steps;
    return m;
}

size_t pisces_model_param_count(const pisces_model *model) {
    (void)model;
    return 2;
}

const char *pisces_model_param_name(const pisces_model *model, size_t i) {
    (void)model;
    return i < 2 ? PARAM_NAMES[i] : NULL;
}

size_t pisces_model_output_count(const pisces_model *model) { return model->n_obs; }

const char *pisces_model_channel_name(const pisces_model *model, size_t i) {
    return i < model->n_obs ? "x" : NULL;
}

pisces_state *pisces_state_create(const pisces_model *model, char *msg, size_t msg_len) {
    pisces_state *s = malloc(sizeof *s);
    if (s) s->trajectory = malloc(model->n_obs * sizeof(double));
    if (!s || !s->trajectory) {
        free(s);
        snprintf(msg, msg_len, "out of memory");
        return NULL;
    }
    s->n = model->n_obs;
    return s;
}

/* Right-hand side of the first-order system (x, v). */
static void rhs(double omega, double zeta, const double y[2], double dy[2]) {
    dy[0] = y[1];
    dy[1] = -2.0 * zeta * omega * y[1] - omega * omega * y[0];
}

int32_t pisces_evaluate(const pisces_model *model, pisces_state *state, const double *params, size_t n_params,
                        double *out, size_t n_out, char *msg, size_t msg_len) {
    if (n_params != 2 || n_out != model->n_obs) {
        snprintf(msg, msg_len, "called with %zu parameters and %zu outputs", n_params, n_out);
        return PISCES_FAILED;
    }
    double omega = params[0], zeta = params[1];
    if (!(omega > 0.0) || !isfinite(omega)) {
        snprintf(msg, msg_len, "omega must be > 0, got %g", omega);
        return PISCES_FAILED;
    }
    if (!(zeta >= 0.0) || !isfinite(zeta)) {
        snprintf(msg, msg_len, "zeta must be >= 0, got %g", zeta);
        return PISCES_FAILED;
    }
    double y[2] = {model->x0, model->v0};
    double h = model->t_final / (double)(model->n_obs * model->steps_per_obs);
    for (size_t k = 0; k < model->n_obs; k++) {
        for (size_t j = 0; j < model->steps_per_obs; j++) {
            double k1[2], k2[2], k3[2], k4[2], t[2];
            rhs(omega, zeta, y, k1);
            for (int i = 0; i < 2; i++) t[i] = y[i] + 0.5 * h * k1[i];
            rhs(omega, zeta, t, k2);
            for (int i = 0; i < 2; i++) t[i] = y[i] + 0.5 * h * k2[i];
            rhs(omega, zeta, t, k3);
            for (int i = 0; i < 2; i++) t[i] = y[i] + h * k3[i];
            rhs(omega, zeta, t, k4);
            for (int i = 0; i < 2; i++) y[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        state->trajectory[k] = y[0];
    }
    memcpy(out, state->trajectory, state->n * sizeof(double));
    return PISCES_OK;
}

void pisces_state_destroy(const pisces_model *model, pisces_state *state) {
    (void)model;
    if (state) free(state->trajectory);
    free(state);
}

void pisces_model_destroy(pisces_model *model) { free(model); }
