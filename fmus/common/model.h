/* The model-facing API of the shared co-simulation glue, for FMI 2.0 (fmi2_glue.c) and
 * FMI 3.0 (fmi3_glue.c) alike; both glues run the model through the shared core (cs_core.c).
 *
 * Like the modelica Reference-FMUs, every plant is one small C file that implements the
 * handful of callbacks below; all FMI bookkeeping (instance states, the integer tick clock,
 * input checks, logging, the fixed-step RK4 integrator) lives in the glue and the core. The
 * API is written in FMI 2 types (fmi2Real, fmi2Integer, fmi2Boolean members), whatever the
 * FMI version of the FMU; the FMI 3.0 glue converts at its interface.
 *
 * Lifecycle (the glue calls these, never the importer; FMI 2.0 names, FMI 3.0 alike):
 *   fmi2Instantiate / fmi2Reset  -> model_variables_set_start (generated), model_set_defaults
 *   fmi2Get* in initialization   -> model_initialize (so outputs reflect the parameters)
 *   fmi2ExitInitializationMode   -> model_check_parameters, model_initialize
 *   fmi2Set* of a tunable parameter after initialization -> model_check_parameters
 *   fmi2DoStep over N ticks, for k = 0 .. N-1:
 *       model_tick(m, k, N)          the per-tick hook: firmware, held (ZOH) inputs
 *       n_substeps RK4 steps of model_derivatives over the tick
 *       model_outputs(m, k, N)       outputs and trace slot k from the new state
 * A callback that returns false has logged why (model_log_error); the glue then returns
 * its FMI version's error status and the instance enters the error state. */
#ifndef MODEL_H
#define MODEL_H

#include <stdbool.h>
#include <stdint.h>

#include "fmi2TypesPlatform.h"
#include "model_variables.h"

/* Upper bound on continuous states of any plant. */
#define MODEL_MAX_STATES 32

/* Co-simulation instance states (FMI 2.0 §4.2.4; FMI 3.0 without event mode enters only
 * instantiated, initialization mode, step complete = Step Mode, terminated, error and
 * fatal), as bits for the allowed-call masks of the glue. */
typedef enum {
    STATE_INSTANTIATED = 1 << 0,
    STATE_INITIALIZATION_MODE = 1 << 1,
    STATE_STEP_COMPLETE = 1 << 2,
    STATE_STEP_IN_PROGRESS = 1 << 3,
    STATE_STEP_FAILED = 1 << 4,
    STATE_STEP_CANCELED = 1 << 5,
    STATE_TERMINATED = 1 << 6,
    STATE_ERROR = 1 << 7,
    STATE_FATAL = 1 << 8
} ModelState;

/* The model's part of an instance; each glue wraps it (first member) with its FMI version's
 * logger callback and environment. */
typedef struct ModelInstance {
    ModelVariables v;              /* all FMI variables, by name */
    double x[MODEL_MAX_STATES];    /* continuous states */
    int64_t tick_count;            /* ticks since time 0; time = tick_count * tick_ns */
    int64_t tick_ns;               /* drive tick, ns (from the parameter 'tick') */
    int64_t start_ns;              /* fmi2SetupExperiment start time, ns */
    double tick_s;                 /* = v.tick, s */
    int n_substeps;                /* RK4 sub-steps per tick: ceil(tick / max_substep) */
    ModelState state;
    char *instance_name;
    bool logging_on;
    bool log_all;                  /* category logAll enabled */
    void *data;                    /* model-private data, MODEL_INFO.data_size bytes */
} ModelInstance;

/* What the glue needs to know about a model (defined once in the plant's model.c). */
typedef struct {
    int n_states;
    size_t data_size;
} ModelInfo;

extern const ModelInfo MODEL_INFO;

/* Model callbacks, implemented by each plant. */
void model_set_defaults(ModelInstance *m);
bool model_check_parameters(ModelInstance *m);
void model_initialize(ModelInstance *m);
void model_derivatives(const ModelInstance *m, const double *x, double *dx);
bool model_tick(ModelInstance *m, int k, int n_ticks);
bool model_outputs(ModelInstance *m, int k, int n_ticks);

/* Glue services for models: messages go to the importer's logger (FMI 2.0 §2.1.5, the
 * FMI 3.0 log message callback). Errors are always logged (category logStatusError); info
 * only with logAll enabled. */
void model_log_error(const ModelInstance *m, const char *format, ...)
    __attribute__((format(printf, 2, 3)));
void model_log_info(const ModelInstance *m, const char *format, ...)
    __attribute__((format(printf, 2, 3)));

#endif /* MODEL_H */
