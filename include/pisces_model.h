/*
 * pisces_model.h: the C ABI of a Pisces model plug-in (a shared library loaded by
 * `[model] type = "plugin"`). See docs/plugins.md.
 *
 * ABI version 1. A plug-in exports every function below with C linkage. All strings are
 * NUL-terminated UTF-8. The host:
 *   - calls pisces_abi_version() first and refuses a library whose answer differs from
 *     the PISCES_ABI_VERSION it was built with;
 *   - calls pisces_model_create() once per configured model with the configuration's
 *     `settings` string, then reads the parameter names, output count and channel names
 *     (the returned pointers must stay valid until pisces_model_destroy);
 *   - creates one state per worker thread with pisces_state_create() and never uses a
 *     state from two threads at once, so a code that keeps mutable state (work arrays,
 *     caches) in the state needs no locking; the model handle itself is only read after
 *     creation and is shared by all threads. A code with global mutable state must be
 *     configured `serial = true`: the host then makes one call at a time;
 *   - calls pisces_evaluate() with n_params parameters and an output buffer of exactly
 *     pisces_model_output_count() values; 0 means success (all outputs written), any
 *     other value a failed evaluation (the sample gets likelihood zero and is counted),
 *     with an optional message written into msg (at most msg_len bytes, NUL included);
 *   - destroys every state with pisces_state_destroy(), then the model with
 *     pisces_model_destroy(), before unloading the library.
 *
 * Errors cannot be contained: a plug-in that crashes (segmentation fault, abort) takes
 * the whole Pisces process with it. For codes that may crash or hang, use an external
 * program model (`[model] type = "program"`), which runs the code in its own process.
 * A Rust plug-in must catch panics (std::panic::catch_unwind) in every exported function.
 */
#ifndef PISCES_MODEL_H
#define PISCES_MODEL_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* The ABI version this header describes. */
#define PISCES_ABI_VERSION 1u

/* Status codes of pisces_evaluate (any non-zero value is a failure). */
#define PISCES_OK 0
#define PISCES_FAILED 1

/* A configured model (opaque to the host). */
typedef struct pisces_model pisces_model;
/* Per-thread working state of a model (opaque to the host). */
typedef struct pisces_state pisces_state;

/* The ABI version the plug-in was built against: return PISCES_ABI_VERSION. */
uint32_t pisces_abi_version(void);

/* Create a model from the configuration's settings string (may be empty). On failure
 * return NULL and write a message into msg (msg_len bytes, NUL included). */
pisces_model *pisces_model_create(const char *settings, char *msg, size_t msg_len);

/* Number of parameters the model takes. */
size_t pisces_model_param_count(const pisces_model *model);

/* Name of parameter i (0 <= i < param count). */
const char *pisces_model_param_name(const pisces_model *model, size_t i);

/* Number of outputs one evaluation writes. */
size_t pisces_model_output_count(const pisces_model *model);

/* Channel name of output i (0 <= i < output count), e.g. "x" or "infected". */
const char *pisces_model_channel_name(const pisces_model *model, size_t i);

/* Create a working state for one thread; NULL (and a message) on failure. */
pisces_state *pisces_state_create(const pisces_model *model, char *msg, size_t msg_len);

/* Evaluate the model at params[0 .. n_params) into out[0 .. n_out); 0 on success. */
int32_t pisces_evaluate(const pisces_model *model, pisces_state *state, const double *params, size_t n_params,
                        double *out, size_t n_out, char *msg, size_t msg_len);

/* Release a state created by pisces_state_create. */
void pisces_state_destroy(const pisces_model *model, pisces_state *state);

/* Release a model created by pisces_model_create. */
void pisces_model_destroy(pisces_model *model);

#ifdef __cplusplus
}
#endif

#endif /* PISCES_MODEL_H */
