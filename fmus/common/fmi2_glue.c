/* Shared FMI 2.0 co-simulation glue for every plant FMU of this project.
 *
 * Design after the Modelica Reference FMUs: the glue owns the FMI
 * state machine (FMI 2.0 §4.2.4 table), an integer tick clock, value access by value
 * reference through the generated metadata table, input checks and a fixed-step classic
 * RK4 integrator; the plant supplies the callbacks of model.h. Every misuse returns
 * fmi2Error with a logged message naming the offending call or value; nothing aborts. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "model.h"

#define MESSAGE_LENGTH 1024

/* Masks of the states in which each call is allowed (FMI 2.0 §4.2.4). */
#define MASK_GET                                                                          \
    (STATE_INITIALIZATION_MODE | STATE_STEP_COMPLETE | STATE_STEP_FAILED |               \
     STATE_STEP_CANCELED | STATE_TERMINATED | STATE_ERROR)
#define MASK_SET (STATE_INSTANTIATED | STATE_INITIALIZATION_MODE | STATE_STEP_COMPLETE)
#define MASK_ANY_BUT_FATAL                                                                \
    (STATE_INSTANTIATED | STATE_INITIALIZATION_MODE | STATE_STEP_COMPLETE |              \
     STATE_STEP_IN_PROGRESS | STATE_STEP_FAILED | STATE_STEP_CANCELED | STATE_TERMINATED | \
     STATE_ERROR)
#define MASK_FREE                                                                         \
    (STATE_INSTANTIATED | STATE_INITIALIZATION_MODE | STATE_STEP_COMPLETE |              \
     STATE_STEP_FAILED | STATE_STEP_CANCELED | STATE_TERMINATED | STATE_ERROR)
#define MASK_STATUS (STATE_STEP_COMPLETE | STATE_STEP_IN_PROGRESS | STATE_STEP_FAILED | \
                     STATE_TERMINATED)

/* Largest |time| in s that converts to int64 ns without overflow, with margin. */
#define MAX_TIME_S 9.0e9

/* ------------------------------------------------------------------ logging */

static void log_message(const ModelInstance *m, fmi2Status status, const char *category,
                        const char *format, va_list args) {
    char buffer[MESSAGE_LENGTH];
    if (m == NULL || m->logger == NULL) return;
    vsnprintf(buffer, sizeof(buffer), format, args);
    /* Pass the text as an argument of "%s": the logger's message is a printf format
     * (FMI 2.0 §2.1.5), and the text may contain '%'. */
    m->logger(m->environment, m->instance_name, status, category, "%s", buffer);
}

void model_log_error(const ModelInstance *m, const char *format, ...) {
    va_list args;
    va_start(args, format);
    log_message(m, fmi2Error, "logStatusError", format, args);
    va_end(args);
}

void model_log_info(const ModelInstance *m, const char *format, ...) {
    va_list args;
    if (m == NULL || !m->logging_on || !m->log_all) return;
    va_start(args, format);
    log_message(m, fmi2OK, "logAll", format, args);
    va_end(args);
}

/* Every fmi2Error goes through here: log, enter the error state (FMI 2.0 §2.1.3: the
 * instance cannot continue; only get, reset and free remain). */
static fmi2Status fail(ModelInstance *m, const char *format, ...)
    __attribute__((format(printf, 2, 3)));

static fmi2Status fail(ModelInstance *m, const char *format, ...) {
    va_list args;
    va_start(args, format);
    log_message(m, fmi2Error, "logStatusError", format, args);
    va_end(args);
    m->state = STATE_ERROR;
    return fmi2Error;
}

static const char *state_name(ModelState s) {
    switch (s) {
        case STATE_INSTANTIATED: return "instantiated";
        case STATE_INITIALIZATION_MODE: return "initialization mode";
        case STATE_STEP_COMPLETE: return "step complete";
        case STATE_STEP_IN_PROGRESS: return "step in progress";
        case STATE_STEP_FAILED: return "step failed";
        case STATE_STEP_CANCELED: return "step canceled";
        case STATE_TERMINATED: return "terminated";
        case STATE_ERROR: return "error";
        case STATE_FATAL: return "fatal";
    }
    return "unknown";
}

/* Check that function f may be called now; log and fail otherwise. A NULL instance is
 * refused without logging (there is no logger to reach). */
#define CHECK_STATE(c, f, mask)                                                           \
    ModelInstance *m = (ModelInstance *)(c);                                              \
    if (m == NULL) return fmi2Error;                                                      \
    if (!(m->state & (mask))) {                                                           \
        return fail(m, "%s must not be called in state '%s'", f, state_name(m->state));  \
    }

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

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    ModelInstance tmp;
    ModelInstance *m;
    (void)fmuResourceLocation;
    (void)visible;
    memset(&tmp, 0, sizeof(tmp));
    tmp.instance_name = (char *)(instanceName ? instanceName : "?");
    tmp.logger = functions ? functions->logger : NULL;
    tmp.environment = functions ? functions->componentEnvironment : NULL;
    if (instanceName == NULL || instanceName[0] == '\0') {
        model_log_error(&tmp, "fmi2Instantiate: instanceName must not be empty");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        model_log_error(&tmp, "fmi2Instantiate: fmuType = %d, but this FMU supports "
                        "co-simulation (%d) only", (int)fmuType, (int)fmi2CoSimulation);
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, MODEL_GUID) != 0) {
        model_log_error(&tmp, "fmi2Instantiate: GUID '%s' does not match this binary's '%s'",
                        fmuGUID ? fmuGUID : "(null)", MODEL_GUID);
        return NULL;
    }
    if (MODEL_INFO.n_states > MODEL_MAX_STATES) {
        model_log_error(&tmp, "fmi2Instantiate: model has %d states, glue supports %d",
                        MODEL_INFO.n_states, MODEL_MAX_STATES);
        return NULL;
    }
    m = (ModelInstance *)calloc(1, sizeof(ModelInstance));
    if (m == NULL) {
        model_log_error(&tmp, "fmi2Instantiate: out of memory");
        return NULL;
    }
    m->instance_name = (char *)malloc(strlen(instanceName) + 1);
    m->data = MODEL_INFO.data_size ? calloc(1, MODEL_INFO.data_size) : NULL;
    if (m->instance_name == NULL || (MODEL_INFO.data_size && m->data == NULL)) {
        model_log_error(&tmp, "fmi2Instantiate: out of memory");
        free(m->instance_name);
        free(m->data);
        free(m);
        return NULL;
    }
    strcpy(m->instance_name, instanceName);
    m->logger = tmp.logger;
    m->environment = tmp.environment;
    m->logging_on = loggingOn ? true : false;
    m->log_all = true;
    m->state = STATE_INSTANTIATED;
    apply_defaults(m);
    model_log_info(m, "fmi2Instantiate: %s instantiated", MODEL_IDENTIFIER_STRING);
    return m;
}

void fmi2FreeInstance(fmi2Component c) {
    ModelInstance *m = (ModelInstance *)c;
    if (m == NULL) return;
    /* FMI 2.0 allows freeing in every state but fatal; free anyway, never leak. */
    free(m->data);
    free(m->instance_name);
    free(m);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    size_t i;
    bool all = false;
    CHECK_STATE(c, "fmi2SetDebugLogging", MASK_ANY_BUT_FATAL);
    for (i = 0; i < nCategories; i++) {
        if (categories == NULL || categories[i] == NULL) {
            return fail(m, "fmi2SetDebugLogging: category %u is NULL", (unsigned)i);
        }
        if (strcmp(categories[i], "logAll") == 0) {
            all = true;
        } else if (strcmp(categories[i], "logStatusError") != 0) {
            return fail(m, "fmi2SetDebugLogging: unknown log category '%s'", categories[i]);
        }
    }
    m->logging_on = loggingOn ? true : false;
    /* nCategories == 0 means all categories (FMI 2.0 §2.1.5) */
    m->log_all = nCategories == 0 ? true : all;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    CHECK_STATE(c, "fmi2SetupExperiment", STATE_INSTANTIATED);
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (!isfinite(startTime) || fabs(startTime) > MAX_TIME_S) {
        return fail(m, "fmi2SetupExperiment: startTime = %g s is not a finite time", startTime);
    }
    m->start_ns = llround(startTime * 1e9);
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    CHECK_STATE(c, "fmi2EnterInitializationMode", STATE_INSTANTIATED);
    m->state = STATE_INITIALIZATION_MODE;
    return fmi2OK;
}

/* The glue's own parameters: the tick must be a whole, positive number of ns. */
static fmi2Status setup_clock(ModelInstance *m) {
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
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    CHECK_STATE(c, "fmi2ExitInitializationMode", STATE_INITIALIZATION_MODE);
    if (setup_clock(m) != fmi2OK) return fmi2Error;
    if (!model_check_parameters(m)) {
        m->state = STATE_ERROR;
        return fmi2Error;
    }
    model_initialize(m);
    m->state = STATE_STEP_COMPLETE;
    model_log_info(m, "fmi2ExitInitializationMode: %d RK4 sub-steps per %lld ns tick",
                   m->n_substeps, (long long)m->tick_ns);
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    CHECK_STATE(c, "fmi2Terminate", STATE_STEP_COMPLETE | STATE_STEP_FAILED);
    m->state = STATE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    CHECK_STATE(c, "fmi2Reset", MASK_FREE);
    m->state = STATE_INSTANTIATED;
    apply_defaults(m);
    return fmi2OK;
}

/* ------------------------------------------------------------------ values */

/* Look a value reference up; log and fail when unknown or of the wrong type. */
static const VariableInfo *lookup(ModelInstance *m, const char *f, fmi2ValueReference vr,
                                  VariableType type) {
    int index;
    if (vr > (fmi2ValueReference)MODEL_MAX_VR || (index = MODEL_VR_INDEX[vr]) < 0) {
        fail(m, "%s: unknown value reference %u", f, (unsigned)vr);
        return NULL;
    }
    if (MODEL_VARIABLE_INFO[index].type != type) {
        fail(m, "%s: variable %s (vr %u) has another type", f, MODEL_VARIABLE_INFO[index].name,
             (unsigned)vr);
        return NULL;
    }
    return &MODEL_VARIABLE_INFO[index];
}

static void *address(ModelInstance *m, const VariableInfo *info) {
    return (char *)&m->v + info->offset;
}

static fmi2Status get_values(fmi2Component c, const char *f, const fmi2ValueReference vr[],
                             size_t nvr, void *value, VariableType type) {
    size_t i;
    CHECK_STATE(c, f, MASK_GET);
    if (nvr > 0 && (vr == NULL || value == NULL)) return fail(m, "%s: NULL argument", f);
    /* In initialization mode the outputs follow the parameters set so far. */
    if (m->state == STATE_INITIALIZATION_MODE) model_initialize(m);
    for (i = 0; i < nvr; i++) {
        const VariableInfo *info = lookup(m, f, vr[i], type);
        if (info == NULL) return fmi2Error;
        switch (type) {
            case VAR_REAL: ((fmi2Real *)value)[i] = *(fmi2Real *)address(m, info); break;
            case VAR_INTEGER: ((fmi2Integer *)value)[i] = *(fmi2Integer *)address(m, info); break;
            case VAR_BOOLEAN: ((fmi2Boolean *)value)[i] = *(fmi2Boolean *)address(m, info); break;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    return get_values(c, "fmi2GetReal", vr, nvr, value, VAR_REAL);
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    return get_values(c, "fmi2GetInteger", vr, nvr, value, VAR_INTEGER);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    return get_values(c, "fmi2GetBoolean", vr, nvr, value, VAR_BOOLEAN);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    CHECK_STATE(c, "fmi2GetString", MASK_GET);
    (void)vr;
    (void)value;
    if (nvr == 0) return fmi2OK;
    return fail(m, "fmi2GetString: this model has no String variables");
}

/* May variable `info` be set in the current state? (FMI 2.0 §4.2.4 and §2.2.7) */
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
 * nothing. Tunable parameters set in step mode are checked by the model at once. */
static fmi2Status set_values(fmi2Component c, const char *f, const fmi2ValueReference vr[],
                             size_t nvr, const void *value, VariableType type) {
    size_t i;
    bool tunable_changed = false;
    CHECK_STATE(c, f, MASK_SET);
    if (nvr > 0 && (vr == NULL || value == NULL)) return fail(m, "%s: NULL argument", f);
    for (i = 0; i < nvr; i++) {
        const VariableInfo *info = lookup(m, f, vr[i], type);
        if (info == NULL || !settable(m, f, info)) return fmi2Error;
        if (type == VAR_REAL && !isfinite(((const fmi2Real *)value)[i])) {
            return fail(m, "%s: %s = %g is not finite", f, info->name,
                        ((const fmi2Real *)value)[i]);
        }
    }
    for (i = 0; i < nvr; i++) {
        const VariableInfo *info = &MODEL_VARIABLE_INFO[MODEL_VR_INDEX[vr[i]]];
        switch (type) {
            case VAR_REAL: *(fmi2Real *)address(m, info) = ((const fmi2Real *)value)[i]; break;
            case VAR_INTEGER:
                *(fmi2Integer *)address(m, info) = ((const fmi2Integer *)value)[i];
                break;
            case VAR_BOOLEAN:
                /* any non-zero fmi2Boolean is true; store 0/1 */
                *(fmi2Boolean *)address(m, info) =
                    ((const fmi2Boolean *)value)[i] ? fmi2True : fmi2False;
                break;
        }
        if (info->causality == CAUSALITY_PARAMETER) tunable_changed = true;
    }
    if (tunable_changed && m->state == STATE_STEP_COMPLETE && !model_check_parameters(m)) {
        m->state = STATE_ERROR;
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    return set_values(c, "fmi2SetReal", vr, nvr, value, VAR_REAL);
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    return set_values(c, "fmi2SetInteger", vr, nvr, value, VAR_INTEGER);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    return set_values(c, "fmi2SetBoolean", vr, nvr, value, VAR_BOOLEAN);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    CHECK_STATE(c, "fmi2SetString", MASK_SET);
    (void)vr;
    (void)value;
    if (nvr == 0) return fmi2OK;
    return fail(m, "fmi2SetString: this model has no String variables");
}

/* ------------------------------------------------------------------ unsupported */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    CHECK_STATE(c, "fmi2GetFMUstate", MASK_FREE);
    (void)FMUstate;
    return fail(m, "fmi2GetFMUstate is not supported (canGetAndSetFMUstate=false)");
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    CHECK_STATE(c, "fmi2SetFMUstate", MASK_FREE);
    (void)FMUstate;
    return fail(m, "fmi2SetFMUstate is not supported (canGetAndSetFMUstate=false)");
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    CHECK_STATE(c, "fmi2FreeFMUstate", MASK_FREE);
    (void)FMUstate;
    return fail(m, "fmi2FreeFMUstate is not supported (canGetAndSetFMUstate=false)");
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    CHECK_STATE(c, "fmi2SerializedFMUstateSize", MASK_FREE);
    (void)FMUstate;
    (void)size;
    return fail(m, "fmi2SerializedFMUstateSize is not supported (canSerializeFMUstate=false)");
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serialized[],
                                 size_t size) {
    CHECK_STATE(c, "fmi2SerializeFMUstate", MASK_FREE);
    (void)FMUstate;
    (void)serialized;
    (void)size;
    return fail(m, "fmi2SerializeFMUstate is not supported (canSerializeFMUstate=false)");
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serialized[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    CHECK_STATE(c, "fmi2DeSerializeFMUstate", MASK_FREE);
    (void)serialized;
    (void)size;
    (void)FMUstate;
    return fail(m, "fmi2DeSerializeFMUstate is not supported (canSerializeFMUstate=false)");
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown[],
                                        size_t nUnknown, const fmi2ValueReference vKnown[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    CHECK_STATE(c, "fmi2GetDirectionalDerivative", MASK_GET);
    (void)vUnknown;
    (void)nUnknown;
    (void)vKnown;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    return fail(m, "fmi2GetDirectionalDerivative is not supported "
                   "(providesDirectionalDerivative=false)");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    CHECK_STATE(c, "fmi2SetRealInputDerivatives", MASK_SET);
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return fail(m, "fmi2SetRealInputDerivatives is not supported (canInterpolateInputs=false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    CHECK_STATE(c, "fmi2GetRealOutputDerivatives",
                STATE_STEP_COMPLETE | STATE_STEP_FAILED | STATE_STEP_CANCELED |
                    STATE_TERMINATED | STATE_ERROR);
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return fail(m, "fmi2GetRealOutputDerivatives is not supported (maxOutputDerivativeOrder=0)");
}

/* ------------------------------------------------------------------ stepping */

/* One classic RK4 step of size h on the model's states (inputs held over the step). */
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

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentCommunicationPoint) {
    int64_t t_ns, h_ns, now_ns, n_ticks;
    int k, j, i;
    double h;
    CHECK_STATE(c, "fmi2DoStep", STATE_STEP_COMPLETE);
    (void)noSetFMUStatePriorToCurrentCommunicationPoint;
    if (!isfinite(currentCommunicationPoint) || fabs(currentCommunicationPoint) > MAX_TIME_S) {
        return fail(m, "fmi2DoStep: currentCommunicationPoint = %g s is not a finite time",
                    currentCommunicationPoint);
    }
    if (!isfinite(communicationStepSize) || !(communicationStepSize > 0.0) ||
        communicationStepSize > MAX_TIME_S) {
        return fail(m, "fmi2DoStep: communicationStepSize = %g s must be finite and > 0",
                    communicationStepSize);
    }
    /* Integer time (docs/architecture.md "Time"): compare in whole ns, never as float sums. */
    t_ns = llround(currentCommunicationPoint * 1e9);
    h_ns = llround(communicationStepSize * 1e9);
    now_ns = m->tick_count * m->tick_ns;
    if (t_ns != now_ns) {
        return fail(m, "fmi2DoStep: currentCommunicationPoint = %.12g s (%lld ns) is not the "
                       "FMU's current time %.12g s (%lld ns)",
                    currentCommunicationPoint, (long long)t_ns, (double)now_ns * 1e-9,
                    (long long)now_ns);
    }
    if (h_ns % m->tick_ns != 0) {
        return fail(m, "fmi2DoStep: communicationStepSize = %.12g s (%lld ns) is not a whole "
                       "number of ticks (tick = %lld ns)",
                    communicationStepSize, (long long)h_ns, (long long)m->tick_ns);
    }
    n_ticks = h_ns / m->tick_ns;
    if (n_ticks > 1000000000LL) {
        return fail(m, "fmi2DoStep: %lld ticks in one step is too many", (long long)n_ticks);
    }
    h = m->tick_s / (double)m->n_substeps;
    for (k = 0; k < (int)n_ticks; k++) {
        if (!model_tick(m, k, (int)n_ticks)) {
            m->state = STATE_ERROR;
            return fmi2Error;
        }
        for (j = 0; j < m->n_substeps; j++) rk4_step(m, m->x, h);
        m->tick_count++;
        for (i = 0; i < MODEL_INFO.n_states; i++) {
            if (!isfinite(m->x[i])) {
                return fail(m, "fmi2DoStep: state %d diverged (%g) at t = %.9f s; check the "
                               "parameters and max_substep",
                            i, m->x[i], (double)(m->tick_count * m->tick_ns) * 1e-9);
            }
        }
        if (!model_outputs(m, k, (int)n_ticks)) {
            m->state = STATE_ERROR;
            return fmi2Error;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    /* Steps run synchronously, so there is never a step in progress to cancel. */
    CHECK_STATE(c, "fmi2CancelStep", STATE_STEP_IN_PROGRESS);
    return fmi2OK;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    CHECK_STATE(c, "fmi2GetStatus", MASK_STATUS);
    (void)s;
    (void)value;
    /* Only meaningful after fmi2Pending, which this FMU never returns (FMI 2.0 §4.2.3). */
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    CHECK_STATE(c, "fmi2GetRealStatus", MASK_STATUS);
    if (s == fmi2LastSuccessfulTime && value != NULL) {
        *value = (double)(m->tick_count * m->tick_ns) * 1e-9;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    CHECK_STATE(c, "fmi2GetIntegerStatus", MASK_STATUS);
    (void)s;
    (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    CHECK_STATE(c, "fmi2GetBooleanStatus", MASK_STATUS);
    if (s == fmi2Terminated && value != NULL) {
        *value = fmi2False; /* the FMU never asks to end the simulation */
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    CHECK_STATE(c, "fmi2GetStringStatus", MASK_STATUS);
    (void)s;
    (void)value;
    return fmi2Discard;
}
