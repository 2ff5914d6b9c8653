/*
 * pisces_likelihood.h: the C ABI of a Pisces log-likelihood plug-in (a shared library loaded
 * by `[target] type = "plugin"`): a code that already computes ln L(theta) for a parameter
 * vector, used without a forward model, noise model or data. See docs/plugins.md.
 *
 * ABI version 1. A plug-in exports every function below with C linkage. All strings are
 * NUL-terminated UTF-8. The rules are those of a model plug-in (pisces_model.h); the host:
 *   - calls pisces_likelihood_abi_version() first and refuses a library whose answer differs
 *     from the PISCES_LIKELIHOOD_ABI_VERSION it was built with;
 *   - calls pisces_likelihood_create() once per configured target with the configuration's
 *     `settings` string, then reads the parameter count and names (the returned pointers
 *     must stay valid until pisces_likelihood_destroy); the priors of the configuration
 *     (`[prior.NAME]`) refer to these names;
 *   - creates one state per worker thread with pisces_likelihood_state_create() and never
 *     uses a state from two threads at once, so a code that keeps mutable state (work
 *     arrays, caches) in the state needs no locking; the likelihood handle itself is only
 *     read after creation and is shared by all threads. A code with global mutable state
 *     must be configured `serial = true`: the host then makes one call at a time;
 *   - calls pisces_ln_likelihood() with n_params parameters; 0 means success (*ln_l
 *     written: a number or -INFINITY for a zero likelihood; NaN and +INFINITY count as a
 *     failure), any other value a failed evaluation (the sample gets likelihood zero and
 *     is counted), with an optional message written into msg (at most msg_len bytes, NUL
 *     included);
 *   - destroys every state with pisces_likelihood_state_destroy(), then the likelihood with
 *     pisces_likelihood_destroy(), before unloading the library.
 *
 * Errors cannot be contained: a plug-in that crashes takes the whole Pisces process with it.
 * For codes that may crash or hang, use an external program (`[target] type = "program"`).
 * A Rust plug-in must catch panics (std::panic::catch_unwind) in every exported function.
 *
 * The names differ from those of pisces_model.h, so one library may export both ABIs.
 */
#ifndef PISCES_LIKELIHOOD_H
#define PISCES_LIKELIHOOD_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* The ABI version this header describes. */
#define PISCES_LIKELIHOOD_ABI_VERSION 1u

/* Status codes of pisces_ln_likelihood (any non-zero value is a failure); as pisces_model.h. */
#ifndef PISCES_OK
#define PISCES_OK 0
#define PISCES_FAILED 1
#endif

/* A configured log-likelihood (opaque to the host). */
typedef struct pisces_likelihood pisces_likelihood;
/* Per-thread working state of a log-likelihood (opaque to the host). */
typedef struct pisces_likelihood_state pisces_likelihood_state;

/* The ABI version the plug-in was built against: return PISCES_LIKELIHOOD_ABI_VERSION. */
uint32_t pisces_likelihood_abi_version(void);

/* Create a log-likelihood from the configuration's settings string (may be empty). On
 * failure return NULL and write a message into msg (msg_len bytes, NUL included). */
pisces_likelihood *pisces_likelihood_create(const char *settings, char *msg, size_t msg_len);

/* Number of parameters (1 to 10 000). */
size_t pisces_likelihood_param_count(const pisces_likelihood *lik);

/* Name of parameter i (0 <= i < param count), distinct and non-empty. */
const char *pisces_likelihood_param_name(const pisces_likelihood *lik, size_t i);

/* Create a working state for one thread; NULL (and a message) on failure. */
pisces_likelihood_state *pisces_likelihood_state_create(const pisces_likelihood *lik, char *msg, size_t msg_len);

/* ln L at params[0 .. n_params) into *ln_l; 0 on success. */
int32_t pisces_ln_likelihood(const pisces_likelihood *lik, pisces_likelihood_state *state, const double *params,
                             size_t n_params, double *ln_l, char *msg, size_t msg_len);

/* Release a state created by pisces_likelihood_state_create. */
void pisces_likelihood_state_destroy(const pisces_likelihood *lik, pisces_likelihood_state *state);

/* Release a log-likelihood created by pisces_likelihood_create. */
void pisces_likelihood_destroy(pisces_likelihood *lik);

#ifdef __cplusplus
}
#endif

#endif /* PISCES_LIKELIHOOD_H */
