/* Shared FMI 3.0 co-simulation glue for every plant FMU of this project.
 *
 * The FMI 3.0 twin of fmi2_glue.c over the same model API (model.h): the plants' model.c,
 * the drive firmware and the generated variable tables are compiled unchanged, and the
 * tick clock and the fixed-step classic RK4 integrator below are the same operations in the
 * same order as in fmi2_glue.c, so an FMI 3.0 FMU steps bit for bit like its FMI 2.0 twin.
 *
 * What differs from FMI 2.0 is only the interface:
 *   - fmi3InstantiateCoSimulation checks the instantiationToken (the content-hash GUID);
 *     event mode and intermediate updates are not offered (hasEventMode="false");
 *   - the start time comes with fmi3EnterInitializationMode (no fmi3SetupExperiment);
 *   - Real variables are Float64, Integer ones Int32, Boolean ones fmi3Boolean (bool), which
 *     the glue converts to and from the model's int-sized fmi2Boolean members;
 *   - the independent variable "time" (s, TIME_VR) is served by the glue, read-only;
 *   - log messages go to the fmi3LogMessageCallback as plain text.
 * Every misuse returns fmi3Error with a logged message naming the offending call or value;
 * the instance then enters the error state (only get, reset and free remain). Functions of
 * other interface types (model exchange, scheduled execution) and of capabilities this FMU
 * does not declare (FMU state, derivatives, clocks, configuration mode) return fmi3Error. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "model.h"
#include "fmi3Functions.h"

#define MESSAGE_LENGTH 1024

/* Value reference of the independent variable "time" in modelDescription.xml (the build
 * refuses a table that uses it). */
#define TIME_VR 0u

/* The model stores Integer variables as fmi2Integer; FMI 3.0 passes them as fmi3Int32. */
typedef char fmi2Integer_is_fmi3Int32[sizeof(fmi2Integer) == sizeof(fmi3Int32) ? 1 : -1];

/* Masks of the states in which each call is allowed (FMI 3.0 co-simulation state machine
 * without event mode; STATE_STEP_COMPLETE is the Step Mode). */
#define MASK_GET (STATE_INITIALIZATION_MODE | STATE_STEP_COMPLETE | STATE_TERMINATED | STATE_ERROR)
#define MASK_SET (STATE_INSTANTIATED | STATE_INITIALIZATION_MODE | STATE_STEP_COMPLETE)
#define MASK_ANY_BUT_FATAL                                                                \
    (STATE_INSTANTIATED | STATE_INITIALIZATION_MODE | STATE_STEP_COMPLETE |              \
     STATE_TERMINATED | STATE_ERROR)

/* Largest |time| in s that converts to int64 ns without overflow, with margin. */
#define MAX_TIME_S 9.0e9

/* An FMI 3.0 instance: the model's instance (first, so the model's ModelInstance pointer
 * is also a pointer to this) and the FMI 3.0 logger. */
typedef struct {
    ModelInstance m;
    fmi3LogMessageCallback log_message;
    fmi3InstanceEnvironment environment;
} Instance3;

/* ------------------------------------------------------------------ logging */

static void log_message(const ModelInstance *m, fmi3Status status, const char *category,
                        const char *format, va_list args) {
    const Instance3 *inst = (const Instance3 *)m;
    char buffer[MESSAGE_LENGTH];
    if (inst == NULL || inst->log_message == NULL) return;
    vsnprintf(buffer, sizeof(buffer), format, args);
    /* FMI 3.0 messages are plain text (no printf format), so '%' needs no escaping. */
    inst->log_message(inst->environment, status, category, buffer);
}

void model_log_error(const ModelInstance *m, const char *format, ...) {
    va_list args;
    va_start(args, format);
    log_message(m, fmi3Error, "logStatusError", format, args);
    va_end(args);
}

void model_log_info(const ModelInstance *m, const char *format, ...) {
    va_list args;
    if (m == NULL || !m->logging_on || !m->log_all) return;
    va_start(args, format);
    log_message(m, fmi3OK, "logAll", format, args);
    va_end(args);
}

/* Every fmi3Error goes through here: log, enter the error state. */
static fmi3Status fail(ModelInstance *m, const char *format, ...)
    __attribute__((format(printf, 2, 3)));

static fmi3Status fail(ModelInstance *m, const char *format, ...) {
    va_list args;
    va_start(args, format);
    log_message(m, fmi3Error, "logStatusError", format, args);
    va_end(args);
    m->state = STATE_ERROR;
    return fmi3Error;
}

static const char *state_name(ModelState s) {
    switch (s) {
        case STATE_INSTANTIATED: return "Instantiated";
        case STATE_INITIALIZATION_MODE: return "Initialization Mode";
        case STATE_STEP_COMPLETE: return "Step Mode";
        case STATE_TERMINATED: return "Terminated";
        case STATE_ERROR: return "error";
        case STATE_FATAL: return "fatal";
        case STATE_STEP_IN_PROGRESS:
        case STATE_STEP_FAILED:
        case STATE_STEP_CANCELED: break; /* FMI 2.0 states, never entered here */
    }
    return "unknown";
}

/* Check that function f may be called now; log and fail otherwise. A NULL instance is
 * refused without logging (there is no logger to reach). */
#define CHECK_STATE(c, f, mask)                                                           \
    ModelInstance *m = (ModelInstance *)(c);                                              \
    if (m == NULL) return fmi3Error;                                                      \
    if (!(m->state & (mask))) {                                                           \
        return fail(m, "%s must not be called in state '%s'", f, state_name(m->state));  \
    }

/* The body of a function this FMU does not provide: state check, then a logged error. */
#define NOT_SUPPORTED(c, f, why)                                                          \
    CHECK_STATE(c, f, MASK_ANY_BUT_FATAL);                                                \
    return fail(m, "%s is not supported (%s)", f, why)

/* ------------------------------------------------------------------ lifecycle */

static void apply_defaults(ModelInstance *m) {
    model_variables_set_start(&m->v);
    memset(m->x, 0, sizeof(m->x));
    if (m->data != NULL) memset(m->data, 0, MODEL_INFO.data_size);
    m->tick_count = 0;
    m->tick_ns = 0;
    m->start_ns = 0;
    m->tick_s = m->v.tick;
    m->n_substeps = 1;
    model_set_defaults(m);
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    Instance3 tmp;
    Instance3 *inst;
    ModelInstance *m;
    const char *f = "fmi3InstantiateCoSimulation";
    (void)resourcePath;
    (void)visible;
    (void)earlyReturnAllowed; /* never returns early: mightReturnEarlyFromDoStep="false" */
    (void)requiredIntermediateVariables;
    (void)intermediateUpdate;
    memset(&tmp, 0, sizeof(tmp));
    tmp.m.instance_name = (char *)(instanceName ? instanceName : "?");
    tmp.log_message = logMessage;
    tmp.environment = instanceEnvironment;
    if (instanceName == NULL || instanceName[0] == '\0') {
        model_log_error(&tmp.m, "%s: instanceName must not be empty", f);
        return NULL;
    }
    if (instantiationToken == NULL || strcmp(instantiationToken, MODEL_GUID) != 0) {
        model_log_error(&tmp.m, "%s: instantiationToken '%s' does not match this binary's '%s'",
                        f, instantiationToken ? instantiationToken : "(null)", MODEL_GUID);
        return NULL;
    }
    if (eventModeUsed) {
        model_log_error(&tmp.m, "%s: eventModeUsed = true, but this FMU has no event mode "
                        "(hasEventMode=\"false\")", f);
        return NULL;
    }
    if (nRequiredIntermediateVariables > 0) {
        model_log_error(&tmp.m, "%s: %u required intermediate variables, but this FMU "
                        "provides no intermediate update (providesIntermediateUpdate=\"false\")",
                        f, (unsigned)nRequiredIntermediateVariables);
        return NULL;
    }
    if (MODEL_INFO.n_states > MODEL_MAX_STATES) {
        model_log_error(&tmp.m, "%s: model has %d states, glue supports %d", f,
                        MODEL_INFO.n_states, MODEL_MAX_STATES);
        return NULL;
    }
    if (MODEL_VR_INDEX[TIME_VR] >= 0) {
        model_log_error(&tmp.m, "%s: value reference %u of 'time' is used by '%s'", f,
                        TIME_VR, MODEL_VARIABLE_INFO[MODEL_VR_INDEX[TIME_VR]].name);
        return NULL;
    }
    inst = (Instance3 *)calloc(1, sizeof(Instance3));
    if (inst == NULL) {
        model_log_error(&tmp.m, "%s: out of memory", f);
        return NULL;
    }
    m = &inst->m;
    m->instance_name = (char *)malloc(strlen(instanceName) + 1);
    m->data = MODEL_INFO.data_size ? calloc(1, MODEL_INFO.data_size) : NULL;
    if (m->instance_name == NULL || (MODEL_INFO.data_size && m->data == NULL)) {
        model_log_error(&tmp.m, "%s: out of memory", f);
        free(m->instance_name);
        free(m->data);
        free(inst);
        return NULL;
    }
    strcpy(m->instance_name, instanceName);
    inst->log_message = logMessage;
    inst->environment = instanceEnvironment;
    m->logger = NULL; /* the FMI 2.0 logger: unused, messages go to log_message */
    m->environment = NULL;
    m->logging_on = loggingOn ? true : false;
    m->log_all = true;
    m->state = STATE_INSTANTIATED;
    apply_defaults(m);
    model_log_info(m, "%s: %s instantiated", f, MODEL_IDENTIFIER_STRING);
    return inst;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    Instance3 tmp;
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    memset(&tmp, 0, sizeof(tmp));
    tmp.m.instance_name = (char *)(instanceName ? instanceName : "?");
    tmp.log_message = logMessage;
    tmp.environment = instanceEnvironment;
    model_log_error(&tmp.m, "fmi3InstantiateModelExchange: this FMU supports co-simulation "
                    "only");
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption) {
    Instance3 tmp;
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    (void)clockUpdate;
    (void)lockPreemption;
    (void)unlockPreemption;
    memset(&tmp, 0, sizeof(tmp));
    tmp.m.instance_name = (char *)(instanceName ? instanceName : "?");
    tmp.log_message = logMessage;
    tmp.environment = instanceEnvironment;
    model_log_error(&tmp.m, "fmi3InstantiateScheduledExecution: this FMU supports "
                    "co-simulation only");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) {
    Instance3 *inst = (Instance3 *)instance;
    if (inst == NULL) return;
    free(inst->m.data);
    free(inst->m.instance_name);
    free(inst);
}

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    size_t i;
    bool all = false;
    CHECK_STATE(instance, "fmi3SetDebugLogging", MASK_ANY_BUT_FATAL);
    for (i = 0; i < nCategories; i++) {
        if (categories == NULL || categories[i] == NULL) {
            return fail(m, "fmi3SetDebugLogging: category %u is NULL", (unsigned)i);
        }
        if (strcmp(categories[i], "logAll") == 0) {
            all = true;
        } else if (strcmp(categories[i], "logStatusError") != 0) {
            return fail(m, "fmi3SetDebugLogging: unknown log category '%s'", categories[i]);
        }
    }
    m->logging_on = loggingOn ? true : false;
    /* nCategories == 0 means all categories */
    m->log_all = nCategories == 0 ? true : all;
    return fmi3OK;
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    CHECK_STATE(instance, "fmi3EnterInitializationMode", STATE_INSTANTIATED);
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (!isfinite(startTime) || fabs(startTime) > MAX_TIME_S) {
        return fail(m, "fmi3EnterInitializationMode: startTime = %g s is not a finite time",
                    startTime);
    }
    m->start_ns = llround(startTime * 1e9);
    m->state = STATE_INITIALIZATION_MODE;
    return fmi3OK;
}

/* The glue's own parameters: the tick must be a whole, positive number of ns (as in
 * fmi2_glue.c). */
static fmi3Status setup_clock(ModelInstance *m) {
    const double tick = m->v.tick;
    const double max_substep = m->v.max_substep;
    double ratio;
    if (!(tick > 0.0) || tick > 1.0) {
        return fail(m, "tick = %g s must be in (0, 1] s", tick);
    }
    m->tick_ns = llround(tick * 1e9);
    if (m->tick_ns <= 0 || fabs(tick * 1e9 - (double)m->tick_ns) > 1e-6) {
        return fail(m, "tick = %.17g s must be a whole number of ns", tick);
    }
    if (!(max_substep > 0.0)) {
        return fail(m, "max_substep = %g s must be > 0", max_substep);
    }
    /* n = ceil(tick / max_substep); the tiny tolerance keeps 125 us / 31.25 us at 4. */
    ratio = tick / max_substep;
    if (ratio > 100000.0) {
        return fail(m, "max_substep = %g s gives %g sub-steps per tick (max 100000)",
                    max_substep, ceil(ratio));
    }
    m->n_substeps = (int)ceil(ratio * (1.0 - 1e-12));
    if (m->n_substeps < 1) m->n_substeps = 1;
    m->tick_s = tick;
    if (m->start_ns % m->tick_ns != 0) {
        return fail(m, "start time %lld ns is not a whole number of ticks (%lld ns)",
                    (long long)m->start_ns, (long long)m->tick_ns);
    }
    m->tick_count = m->start_ns / m->tick_ns;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    CHECK_STATE(instance, "fmi3ExitInitializationMode", STATE_INITIALIZATION_MODE);
    if (setup_clock(m) != fmi3OK) return fmi3Error;
    if (!model_check_parameters(m)) {
        m->state = STATE_ERROR;
        return fmi3Error;
    }
    model_initialize(m);
    m->state = STATE_STEP_COMPLETE; /* no event mode: straight into Step Mode */
    model_log_info(m, "fmi3ExitInitializationMode: %d RK4 sub-steps per %lld ns tick",
                   m->n_substeps, (long long)m->tick_ns);
    return fmi3OK;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    NOT_SUPPORTED(instance, "fmi3EnterEventMode", "hasEventMode=false");
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    /* Only the way out of Event Mode, which this FMU never enters. */
    NOT_SUPPORTED(instance, "fmi3EnterStepMode", "hasEventMode=false");
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    CHECK_STATE(instance, "fmi3Terminate", STATE_STEP_COMPLETE);
    m->state = STATE_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    CHECK_STATE(instance, "fmi3Reset", MASK_ANY_BUT_FATAL);
    m->state = STATE_INSTANTIATED;
    apply_defaults(m);
    return fmi3OK;
}

/* ------------------------------------------------------------------ values */

/* Time of the instance in s: the start time until the clock runs, then the tick clock;
 * the double nearest to the whole ns (divided, not multiplied by 1e-9, which is inexact). */
static double current_time(const ModelInstance *m) {
    if (m->state == STATE_INSTANTIATED || m->state == STATE_INITIALIZATION_MODE) {
        return (double)m->start_ns / 1e9;
    }
    return (double)(m->tick_count * m->tick_ns) / 1e9;
}

/* FMI 3.0 name of a variable type. */
static const char *type_name_of(VariableType type) {
    switch (type) {
        case VAR_REAL: return "Float64";
        case VAR_INTEGER: return "Int32";
        case VAR_BOOLEAN: return "Boolean";
    }
    return "?";
}

/* Look a value reference up; log and fail when unknown or of the wrong type. */
static const VariableInfo *lookup(ModelInstance *m, const char *f, fmi3ValueReference vr,
                                  VariableType type) {
    int index;
    if (vr > (fmi3ValueReference)MODEL_MAX_VR || (index = MODEL_VR_INDEX[vr]) < 0) {
        if (vr == TIME_VR) {
            fail(m, "%s: time (vr %u) is Float64, not %s", f, (unsigned)vr, type_name_of(type));
        } else {
            fail(m, "%s: unknown value reference %u", f, (unsigned)vr);
        }
        return NULL;
    }
    if (MODEL_VARIABLE_INFO[index].type != type) {
        fail(m, "%s: variable %s (vr %u) is %s, not %s", f, MODEL_VARIABLE_INFO[index].name,
             (unsigned)vr, type_name_of(MODEL_VARIABLE_INFO[index].type), type_name_of(type));
        return NULL;
    }
    return &MODEL_VARIABLE_INFO[index];
}

static void *address(ModelInstance *m, const VariableInfo *info) {
    return (char *)&m->v + info->offset;
}

/* Common checks of a get or set call: state, arguments, one value per scalar variable. */
static bool check_call(ModelInstance *m, const char *f, const fmi3ValueReference vr[],
                       size_t nvr, const void *values, size_t n_values) {
    if (nvr > 0 && (vr == NULL || values == NULL)) {
        fail(m, "%s: NULL argument", f);
        return false;
    }
    if (n_values != nvr) {
        fail(m, "%s: nValues = %u, but %u value references of scalar variables", f,
             (unsigned)n_values, (unsigned)nvr);
        return false;
    }
    return true;
}

static fmi3Status get_values(fmi3Instance instance, const char *f, const fmi3ValueReference vr[],
                             size_t nvr, void *values, size_t n_values, VariableType type) {
    size_t i;
    CHECK_STATE(instance, f, MASK_GET);
    if (!check_call(m, f, vr, nvr, values, n_values)) return fmi3Error;
    /* In initialization mode the outputs follow the parameters set so far. */
    if (m->state == STATE_INITIALIZATION_MODE) model_initialize(m);
    for (i = 0; i < nvr; i++) {
        const VariableInfo *info;
        if (type == VAR_REAL && vr[i] == TIME_VR) {
            ((fmi3Float64 *)values)[i] = current_time(m);
            continue;
        }
        info = lookup(m, f, vr[i], type);
        if (info == NULL) return fmi3Error;
        switch (type) {
            case VAR_REAL: ((fmi3Float64 *)values)[i] = *(fmi2Real *)address(m, info); break;
            case VAR_INTEGER:
                ((fmi3Int32 *)values)[i] = (fmi3Int32)*(fmi2Integer *)address(m, info);
                break;
            case VAR_BOOLEAN:
                ((fmi3Boolean *)values)[i] = *(fmi2Boolean *)address(m, info) ? fmi3True
                                                                              : fmi3False;
                break;
        }
    }
    return fmi3OK;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues) {
    return get_values(instance, "fmi3GetFloat64", valueReferences, nValueReferences, values,
                      nValues, VAR_REAL);
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Int32 values[], size_t nValues) {
    return get_values(instance, "fmi3GetInt32", valueReferences, nValueReferences, values,
                      nValues, VAR_INTEGER);
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Boolean values[], size_t nValues) {
    return get_values(instance, "fmi3GetBoolean", valueReferences, nValueReferences, values,
                      nValues, VAR_BOOLEAN);
}

/* May variable `info` be set in the current state? */
static bool settable(ModelInstance *m, const char *f, const VariableInfo *info) {
    if (info->causality == CAUSALITY_OUTPUT || info->causality == CAUSALITY_LOCAL) {
        fail(m, "%s: %s is an output and cannot be set", f, info->name);
        return false;
    }
    if (m->state == STATE_STEP_COMPLETE && info->causality == CAUSALITY_PARAMETER &&
        info->variability == VARIABILITY_FIXED) {
        fail(m, "%s: %s is a fixed parameter and cannot be set after initialization", f,
             info->name);
        return false;
    }
    return true;
}

/* Set values: validate every element first, then write, so a refused call changes
 * nothing. Tunable parameters set in Step Mode are checked by the model at once. */
static fmi3Status set_values(fmi3Instance instance, const char *f, const fmi3ValueReference vr[],
                             size_t nvr, const void *values, size_t n_values,
                             VariableType type) {
    size_t i;
    bool tunable_changed = false;
    CHECK_STATE(instance, f, MASK_SET);
    if (!check_call(m, f, vr, nvr, values, n_values)) return fmi3Error;
    for (i = 0; i < nvr; i++) {
        const VariableInfo *info;
        if (type == VAR_REAL && vr[i] == TIME_VR) {
            return fail(m, "%s: time (vr %u) is the independent variable and cannot be set", f,
                        (unsigned)vr[i]);
        }
        info = lookup(m, f, vr[i], type);
        if (info == NULL || !settable(m, f, info)) return fmi3Error;
        if (type == VAR_REAL && !isfinite(((const fmi3Float64 *)values)[i])) {
            return fail(m, "%s: %s = %g is not finite", f, info->name,
                        ((const fmi3Float64 *)values)[i]);
        }
    }
    for (i = 0; i < nvr; i++) {
        const VariableInfo *info = &MODEL_VARIABLE_INFO[MODEL_VR_INDEX[vr[i]]];
        switch (type) {
            case VAR_REAL:
                *(fmi2Real *)address(m, info) = ((const fmi3Float64 *)values)[i];
                break;
            case VAR_INTEGER:
                *(fmi2Integer *)address(m, info) = (fmi2Integer)((const fmi3Int32 *)values)[i];
                break;
            case VAR_BOOLEAN:
                *(fmi2Boolean *)address(m, info) =
                    ((const fmi3Boolean *)values)[i] ? fmi2True : fmi2False;
                break;
        }
        if (info->causality == CAUSALITY_PARAMETER) tunable_changed = true;
    }
    if (tunable_changed && m->state == STATE_STEP_COMPLETE && !model_check_parameters(m)) {
        m->state = STATE_ERROR;
        return fmi3Error;
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues) {
    return set_values(instance, "fmi3SetFloat64", valueReferences, nValueReferences, values,
                      nValues, VAR_REAL);
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Int32 values[], size_t nValues) {
    return set_values(instance, "fmi3SetInt32", valueReferences, nValueReferences, values,
                      nValues, VAR_INTEGER);
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Boolean values[], size_t nValues) {
    return set_values(instance, "fmi3SetBoolean", valueReferences, nValueReferences, values,
                      nValues, VAR_BOOLEAN);
}

/* Get or set of a type the model has no variables of: fine for zero value references,
 * else the first one is either unknown or of another type. */
static fmi3Status no_variables(fmi3Instance instance, const char *f, int mask,
                               const fmi3ValueReference vr[], size_t nvr,
                               const char *type_name) {
    CHECK_STATE(instance, f, mask);
    if (nvr == 0) return fmi3OK;
    if (vr == NULL) return fail(m, "%s: NULL argument", f);
    if (vr[0] == TIME_VR) {
        return fail(m, "%s: time (vr %u) is Float64, not %s", f, (unsigned)vr[0], type_name);
    }
    if (vr[0] <= (fmi3ValueReference)MODEL_MAX_VR && MODEL_VR_INDEX[vr[0]] >= 0) {
        const VariableInfo *info = &MODEL_VARIABLE_INFO[MODEL_VR_INDEX[vr[0]]];
        return fail(m, "%s: variable %s (vr %u) is %s, not %s (this model has no %s variables)",
                    f, info->name, (unsigned)vr[0], type_name_of(info->type), type_name,
                    type_name);
    }
    return fail(m, "%s: unknown value reference %u", f, (unsigned)vr[0]);
}

#define NO_GETTER(fn, T, type_name)                                                       \
    fmi3Status fn(fmi3Instance instance, const fmi3ValueReference valueReferences[],      \
                  size_t nValueReferences, T values[], size_t nValues) {                  \
        (void)values;                                                                     \
        (void)nValues;                                                                    \
        return no_variables(instance, #fn, MASK_GET, valueReferences, nValueReferences,  \
                            type_name);                                                   \
    }

#define NO_SETTER(fn, T, type_name)                                                       \
    fmi3Status fn(fmi3Instance instance, const fmi3ValueReference valueReferences[],      \
                  size_t nValueReferences, const T values[], size_t nValues) {            \
        (void)values;                                                                     \
        (void)nValues;                                                                    \
        return no_variables(instance, #fn, MASK_SET, valueReferences, nValueReferences,  \
                            type_name);                                                   \
    }

NO_GETTER(fmi3GetFloat32, fmi3Float32, "Float32")
NO_GETTER(fmi3GetInt8, fmi3Int8, "Int8")
NO_GETTER(fmi3GetUInt8, fmi3UInt8, "UInt8")
NO_GETTER(fmi3GetInt16, fmi3Int16, "Int16")
NO_GETTER(fmi3GetUInt16, fmi3UInt16, "UInt16")
NO_GETTER(fmi3GetUInt32, fmi3UInt32, "UInt32")
NO_GETTER(fmi3GetInt64, fmi3Int64, "Int64")
NO_GETTER(fmi3GetUInt64, fmi3UInt64, "UInt64")
NO_GETTER(fmi3GetString, fmi3String, "String")

NO_SETTER(fmi3SetFloat32, fmi3Float32, "Float32")
NO_SETTER(fmi3SetInt8, fmi3Int8, "Int8")
NO_SETTER(fmi3SetUInt8, fmi3UInt8, "UInt8")
NO_SETTER(fmi3SetInt16, fmi3Int16, "Int16")
NO_SETTER(fmi3SetUInt16, fmi3UInt16, "UInt16")
NO_SETTER(fmi3SetUInt32, fmi3UInt32, "UInt32")
NO_SETTER(fmi3SetInt64, fmi3Int64, "Int64")
NO_SETTER(fmi3SetUInt64, fmi3UInt64, "UInt64")
NO_SETTER(fmi3SetString, fmi3String, "String")

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, size_t valueSizes[], fmi3Binary values[],
                         size_t nValues) {
    (void)valueSizes;
    (void)values;
    (void)nValues;
    return no_variables(instance, "fmi3GetBinary", MASK_GET, valueReferences,
                        nValueReferences, "Binary");
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues) {
    (void)valueSizes;
    (void)values;
    (void)nValues;
    return no_variables(instance, "fmi3SetBinary", MASK_SET, valueReferences,
                        nValueReferences, "Binary");
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Clock values[]) {
    (void)values;
    return no_variables(instance, "fmi3GetClock", MASK_GET, valueReferences, nValueReferences,
                        "Clock");
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Clock values[]) {
    (void)values;
    return no_variables(instance, "fmi3SetClock", MASK_SET, valueReferences, nValueReferences,
                        "Clock");
}

/* ------------------------------------------------------------------ unsupported */

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance,
                                               fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    (void)valueReference;
    (void)nDependencies;
    NOT_SUPPORTED(instance, "fmi3GetNumberOfVariableDependencies",
                  "no dependencies are declared: every output may depend on every input");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent;
    (void)elementIndicesOfDependent;
    (void)independents;
    (void)elementIndicesOfIndependents;
    (void)dependencyKinds;
    (void)nDependencies;
    NOT_SUPPORTED(instance, "fmi3GetVariableDependencies",
                  "no dependencies are declared: every output may depend on every input");
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    (void)FMUState;
    NOT_SUPPORTED(instance, "fmi3GetFMUState", "canGetAndSetFMUState=false");
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    (void)FMUState;
    NOT_SUPPORTED(instance, "fmi3SetFMUState", "canGetAndSetFMUState=false");
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    (void)FMUState;
    NOT_SUPPORTED(instance, "fmi3FreeFMUState", "canGetAndSetFMUState=false");
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState,
                                      size_t *size) {
    (void)FMUState;
    (void)size;
    NOT_SUPPORTED(instance, "fmi3SerializedFMUStateSize", "canSerializeFMUState=false");
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size) {
    (void)FMUState;
    (void)serializedState;
    (void)size;
    NOT_SUPPORTED(instance, "fmi3SerializeFMUState", "canSerializeFMUState=false");
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState) {
    (void)serializedState;
    (void)size;
    (void)FMUState;
    NOT_SUPPORTED(instance, "fmi3DeserializeFMUState", "canSerializeFMUState=false");
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[],
                                        size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns;
    (void)nUnknowns;
    (void)knowns;
    (void)nKnowns;
    (void)seed;
    (void)nSeed;
    (void)sensitivity;
    (void)nSensitivity;
    NOT_SUPPORTED(instance, "fmi3GetDirectionalDerivative",
                  "providesDirectionalDerivatives=false");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns;
    (void)nUnknowns;
    (void)knowns;
    (void)nKnowns;
    (void)seed;
    (void)nSeed;
    (void)sensitivity;
    (void)nSensitivity;
    NOT_SUPPORTED(instance, "fmi3GetAdjointDerivative", "providesAdjointDerivatives=false");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    NOT_SUPPORTED(instance, "fmi3EnterConfigurationMode", "no structural parameters");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    NOT_SUPPORTED(instance, "fmi3ExitConfigurationMode", "no structural parameters");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance,
                                  const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)intervals;
    (void)qualifiers;
    NOT_SUPPORTED(instance, "fmi3GetIntervalDecimal", "no clocks");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance,
                                   const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[],
                                   fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    (void)qualifiers;
    NOT_SUPPORTED(instance, "fmi3GetIntervalFraction", "no clocks");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)shifts;
    NOT_SUPPORTED(instance, "fmi3GetShiftDecimal", "no clocks");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[],
                                fmi3UInt64 resolutions[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    NOT_SUPPORTED(instance, "fmi3GetShiftFraction", "no clocks");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance,
                                  const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)intervals;
    NOT_SUPPORTED(instance, "fmi3SetIntervalDecimal", "no clocks");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance,
                                   const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    NOT_SUPPORTED(instance, "fmi3SetIntervalFraction", "no clocks");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)shifts;
    NOT_SUPPORTED(instance, "fmi3SetShiftDecimal", "no clocks");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    NOT_SUPPORTED(instance, "fmi3SetShiftFraction", "no clocks");
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    NOT_SUPPORTED(instance, "fmi3EvaluateDiscreteStates", "providesEvaluateDiscreteStates=false");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    (void)discreteStatesNeedUpdate;
    (void)terminateSimulation;
    (void)nominalsOfContinuousStatesChanged;
    (void)valuesOfContinuousStatesChanged;
    (void)nextEventTimeDefined;
    (void)nextEventTime;
    NOT_SUPPORTED(instance, "fmi3UpdateDiscreteStates", "hasEventMode=false");
}

/* Model exchange: not offered (the instance is always a co-simulation one). */

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    NOT_SUPPORTED(instance, "fmi3EnterContinuousTimeMode", "co-simulation only");
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    (void)enterEventMode;
    (void)terminateSimulation;
    NOT_SUPPORTED(instance, "fmi3CompletedIntegratorStep", "co-simulation only");
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    (void)time;
    NOT_SUPPORTED(instance, "fmi3SetTime", "co-simulation only");
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    (void)continuousStates;
    (void)nContinuousStates;
    NOT_SUPPORTED(instance, "fmi3SetContinuousStates", "co-simulation only");
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    (void)derivatives;
    (void)nContinuousStates;
    NOT_SUPPORTED(instance, "fmi3GetContinuousStateDerivatives", "co-simulation only");
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[],
                                  size_t nEventIndicators) {
    (void)eventIndicators;
    (void)nEventIndicators;
    NOT_SUPPORTED(instance, "fmi3GetEventIndicators", "co-simulation only");
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    (void)continuousStates;
    (void)nContinuousStates;
    NOT_SUPPORTED(instance, "fmi3GetContinuousStates", "co-simulation only");
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates) {
    (void)nominals;
    (void)nContinuousStates;
    NOT_SUPPORTED(instance, "fmi3GetNominalsOfContinuousStates", "co-simulation only");
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    (void)nEventIndicators;
    NOT_SUPPORTED(instance, "fmi3GetNumberOfEventIndicators", "co-simulation only");
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    (void)nContinuousStates;
    NOT_SUPPORTED(instance, "fmi3GetNumberOfContinuousStates", "co-simulation only");
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference;
    (void)activationTime;
    NOT_SUPPORTED(instance, "fmi3ActivateModelPartition", "co-simulation only");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance,
                                    const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[],
                                    fmi3Float64 values[], size_t nValues) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)orders;
    (void)values;
    (void)nValues;
    NOT_SUPPORTED(instance, "fmi3GetOutputDerivatives", "maxOutputDerivativeOrder=0");
}

/* ------------------------------------------------------------------ stepping */

/* One classic RK4 step of size h on the model's states (inputs held over the step); the
 * same operations in the same order as in fmi2_glue.c. */
static void rk4_step(const ModelInstance *m, double *x, double h) {
    double k1[MODEL_MAX_STATES], k2[MODEL_MAX_STATES], k3[MODEL_MAX_STATES];
    double k4[MODEL_MAX_STATES], tmp[MODEL_MAX_STATES];
    const int n = MODEL_INFO.n_states;
    int i;
    model_derivatives(m, x, k1);
    for (i = 0; i < n; i++) tmp[i] = x[i] + 0.5 * h * k1[i];
    model_derivatives(m, tmp, k2);
    for (i = 0; i < n; i++) tmp[i] = x[i] + 0.5 * h * k2[i];
    model_derivatives(m, tmp, k3);
    for (i = 0; i < n; i++) tmp[i] = x[i] + h * k3[i];
    model_derivatives(m, tmp, k4);
    for (i = 0; i < n; i++) x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    int64_t t_ns, h_ns, now_ns, n_ticks;
    int k, j, i;
    double h;
    CHECK_STATE(instance, "fmi3DoStep", STATE_STEP_COMPLETE);
    (void)noSetFMUStatePriorToCurrentPoint;
    /* No events, never asks to end the simulation, never returns early. */
    if (eventHandlingNeeded != NULL) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation != NULL) *terminateSimulation = fmi3False;
    if (earlyReturn != NULL) *earlyReturn = fmi3False;
    if (lastSuccessfulTime != NULL) *lastSuccessfulTime = current_time(m);
    if (!isfinite(currentCommunicationPoint) || fabs(currentCommunicationPoint) > MAX_TIME_S) {
        return fail(m, "fmi3DoStep: currentCommunicationPoint = %g s is not a finite time",
                    currentCommunicationPoint);
    }
    if (!isfinite(communicationStepSize) || !(communicationStepSize > 0.0) ||
        communicationStepSize > MAX_TIME_S) {
        return fail(m, "fmi3DoStep: communicationStepSize = %g s must be finite and > 0",
                    communicationStepSize);
    }
    /* Integer time (docs/architecture.md "Time"): compare in whole ns, never as float sums. */
    t_ns = llround(currentCommunicationPoint * 1e9);
    h_ns = llround(communicationStepSize * 1e9);
    now_ns = m->tick_count * m->tick_ns;
    if (t_ns != now_ns) {
        return fail(m, "fmi3DoStep: currentCommunicationPoint = %.12g s (%lld ns) is not the "
                       "FMU's current time %.12g s (%lld ns)",
                    currentCommunicationPoint, (long long)t_ns, (double)now_ns * 1e-9,
                    (long long)now_ns);
    }
    if (h_ns % m->tick_ns != 0) {
        return fail(m, "fmi3DoStep: communicationStepSize = %.12g s (%lld ns) is not a whole "
                       "number of ticks (tick = %lld ns)",
                    communicationStepSize, (long long)h_ns, (long long)m->tick_ns);
    }
    n_ticks = h_ns / m->tick_ns;
    if (n_ticks > 1000000000LL) {
        return fail(m, "fmi3DoStep: %lld ticks in one step is too many", (long long)n_ticks);
    }
    h = m->tick_s / (double)m->n_substeps;
    for (k = 0; k < (int)n_ticks; k++) {
        if (!model_tick(m, k, (int)n_ticks)) {
            m->state = STATE_ERROR;
            return fmi3Error;
        }
        for (j = 0; j < m->n_substeps; j++) rk4_step(m, m->x, h);
        m->tick_count++;
        for (i = 0; i < MODEL_INFO.n_states; i++) {
            if (!isfinite(m->x[i])) {
                return fail(m, "fmi3DoStep: state %d diverged (%g) at t = %.9f s; check the "
                               "parameters and max_substep",
                            i, m->x[i], (double)(m->tick_count * m->tick_ns) * 1e-9);
            }
        }
        if (!model_outputs(m, k, (int)n_ticks)) {
            m->state = STATE_ERROR;
            return fmi3Error;
        }
    }
    if (lastSuccessfulTime != NULL) *lastSuccessfulTime = current_time(m);
    return fmi3OK;
}
