/* The co-simulation core shared by the FMI 2.0 glue (fmi2_glue.c) and the FMI 3.0 glue
 * (fmi3_glue.c): one implementation of what both standards do alike.
 *
 * The core owns the instance's bookkeeping (allocation, start values, debug-logging
 * categories), the integer tick clock (start time, tick and RK4 sub-steps from the glue
 * parameters 'tick' and 'max_substep'), the doStep loop (firmware tick, RK4, outputs),
 * value-reference lookups and the typed get/set loops over the generated variable table. It
 * speaks the model's types (model.h: fmi2Real, fmi2Integer, fmi2Boolean members) and returns
 * true (done) or false (refused: logged, instance in the error state); each glue keeps the
 * API of its FMI version: function names and signatures, state masks, status enums, the
 * importer's Boolean type, the logger callback and, in FMI 3.0, the variable 'time'.
 *
 * A call name `f` in the arguments below is the FMI function that was called; it starts
 * the messages the core logs. */
#ifndef CS_CORE_H
#define CS_CORE_H

#include <stdarg.h>
#include <stdbool.h>
#include <stddef.h>

#include "model.h"

/* ------------------------------------------------------------------ glue hooks
 * Defined once by the glue an FMU is built with (fmi2_glue.c or fmi3_glue.c). */

/* Pass one message to the importer's logger: an error (category logStatusError) or an
 * info (logAll); model_log_info has already checked that info messages are on. */
void glue_log(const ModelInstance *m, bool error, const char *category, const char *format,
              va_list args);

/* Name of an instance state in the messages, as the glue's FMI version calls it. */
const char *glue_state_name(ModelState s);

/* A get of Real value reference vr that the glue serves itself (FMI 3.0: 'time'): true with
 * *value written; false for every other value reference. */
bool glue_get_own_real(const ModelInstance *m, fmi2ValueReference vr, fmi2Real *value);

/* Refuse value reference vr of a get (set = false) or set (set = true) of `type`: it is no
 * model variable of that type (unknown, another type, or one the glue serves). Logs why
 * through cs_fail. */
void glue_refuse_reference(ModelInstance *m, const char *f, fmi2ValueReference vr,
                           VariableType type, bool set);

/* Element i of the importer's Boolean array: written from the model's value (get), read
 * as the model's 0/1 (set). */
void glue_put_boolean(void *values, size_t i, fmi2Boolean value);
fmi2Boolean glue_take_boolean(const void *values, size_t i);

/* ------------------------------------------------------------------ core services */

/* Log an error and enter the error state (the instance cannot continue; only get, reset
 * and free remain). Returns false, for `return cs_fail(...)`. */
bool cs_fail(ModelInstance *m, const char *format, ...) __attribute__((format(printf, 2, 3)));

/* May function f be called in the current state (a bit of `mask`)? A NULL instance is
 * refused without logging (there is no logger to reach), any other misuse logged. */
bool cs_check_state(ModelInstance *m, const char *f, int mask);

/* A new instance of `size` bytes (the glue's instance struct, with its ModelInstance first),
 * a copy of `proto` (the glue's logger, instance_name the importer's string) with its own
 * name and model data, in state instantiated with the start values. NULL when it cannot be
 * made, after logging why through `proto`. */
ModelInstance *cs_instantiate(const ModelInstance *proto, size_t size, const char *f,
                              bool logging_on);
void cs_free_instance(ModelInstance *m);

/* Switch logging on or off and select the categories (none: all of them). */
bool cs_set_debug_logging(ModelInstance *m, const char *f, bool logging_on, size_t n_categories,
                          const char *const categories[]);

/* The start time of the experiment, s: a finite time, kept in whole ns. */
bool cs_set_start_time(ModelInstance *m, const char *f, double start_time);

/* Leave initialization mode: set the tick clock up from the glue parameters, have the model
 * check its parameters and initialize, enter step mode (STATE_STEP_COMPLETE). */
bool cs_exit_initialization_mode(ModelInstance *m, const char *f);

/* Back to the instantiated state with the start values. */
void cs_reset(ModelInstance *m);

/* The model variable of value reference vr, or NULL if there is none. */
const VariableInfo *cs_variable(fmi2ValueReference vr);

/* Get or set nvr values of one type. Real values are fmi2Real (double), Integer values
 * fmi2Integer, Boolean values the importer's type through the glue hooks. A get in
 * initialization mode first lets the model initialize, so that outputs follow the parameters
 * set so far. A set validates every element before it writes any, so a refused call changes
 * nothing; tunable parameters set in step mode are checked by the model at once. */
bool cs_get_values(ModelInstance *m, const char *f, const fmi2ValueReference vr[], size_t nvr,
                   void *values, VariableType type);
bool cs_set_values(ModelInstance *m, const char *f, const fmi2ValueReference vr[], size_t nvr,
                   const void *values, VariableType type);

/* One communication step from current_time over step_size (s), both whole ticks on the
 * integer clock: for each tick the model's tick hook, n_substeps RK4 steps of its
 * derivatives, then its outputs. */
bool cs_do_step(ModelInstance *m, const char *f, double current_time, double step_size);

#endif /* CS_CORE_H */
