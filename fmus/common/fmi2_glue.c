/* Shared FMI 2.0 co-simulation glue for every plant FMU of this project.
 *
 * Design after the Modelica Reference FMUs: the glue owns the FMI 2.0 interface and its
 * state machine (FMI 2.0 §4.2.4 table); the shared core (cs_core.c, also under the FMI 3.0
 * glue) keeps the integer tick clock, value access by value reference through the generated
 * metadata table, input checks and the fixed-step classic RK4 integrator; the plant supplies
 * the callbacks of model.h. What is FMI 2.0's own stays here: the function names and
 * signatures, the state masks, fmi2Status, the int-sized fmi2Boolean of the importer's arrays
 * and the printf-style logger. Every misuse returns fmi2Error with a logged message naming the
 * offending call or value; nothing aborts. */
#include <stdio.h>
#include <string.h>

#include "cs_core.h"
#include "fmi2Functions.h"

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

/* An FMI 2.0 instance: the model's instance (first, so the model's ModelInstance pointer
 * is also a pointer to this) and the FMI 2.0 logger. */
typedef struct {
    ModelInstance m;
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment environment;
} Instance2;

/* The status of a core call: fmi2OK, or fmi2Error when it was refused (and logged). */
#define STATUS(ok) ((ok) ? fmi2OK : fmi2Error)

/* ------------------------------------------------------------------ glue hooks */

void glue_log(const ModelInstance *m, bool error, const char *category, const char *format,
              va_list args) {
    const Instance2 *inst = (const Instance2 *)m;
    char buffer[MESSAGE_LENGTH];
    if (inst == NULL || inst->logger == NULL) return;
    vsnprintf(buffer, sizeof(buffer), format, args);
    /* Pass the text as an argument of "%s": the logger's message is a printf format
     * (FMI 2.0 §2.1.5), and the text may contain '%'. */
    inst->logger(inst->environment, m->instance_name, error ? fmi2Error : fmi2OK, category,
                 "%s", buffer);
}

const char *glue_state_name(ModelState s) {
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

bool glue_get_own_real(const ModelInstance *m, fmi2ValueReference vr, fmi2Real *value) {
    (void)m;
    (void)vr;
    (void)value;
    return false; /* every FMI 2.0 variable is a model variable */
}

void glue_refuse_reference(ModelInstance *m, const char *f, fmi2ValueReference vr,
                           VariableType type, bool set) {
    const VariableInfo *info = cs_variable(vr);
    (void)type;
    (void)set;
    if (info == NULL) {
        cs_fail(m, "%s: unknown value reference %u", f, (unsigned)vr);
    } else {
        cs_fail(m, "%s: variable %s (vr %u) has another type", f, info->name, (unsigned)vr);
    }
}

void glue_put_boolean(void *values, size_t i, fmi2Boolean value) {
    ((fmi2Boolean *)values)[i] = value;
}

fmi2Boolean glue_take_boolean(const void *values, size_t i) {
    /* any non-zero fmi2Boolean is true; store 0/1 */
    return ((const fmi2Boolean *)values)[i] ? fmi2True : fmi2False;
}

/* Check that function f may be called now; log and fail otherwise (a NULL instance
 * without logging). */
#define CHECK_STATE(c, f, mask)                                                           \
    ModelInstance *m = (ModelInstance *)(c);                                              \
    if (!cs_check_state(m, f, mask)) return fmi2Error

/* The body of a function this FMU does not provide: state check, then a logged error. */
#define NOT_SUPPORTED(c, f, mask, why)                                                    \
    CHECK_STATE(c, f, mask);                                                              \
    cs_fail(m, "%s is not supported (%s)", f, why);                                       \
    return fmi2Error

/* ------------------------------------------------------------------ lifecycle */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    Instance2 tmp;
    const char *f = "fmi2Instantiate";
    (void)fmuResourceLocation;
    (void)visible;
    memset(&tmp, 0, sizeof(tmp));
    tmp.m.instance_name = (char *)(instanceName ? instanceName : "?");
    tmp.logger = functions ? functions->logger : NULL;
    tmp.environment = functions ? functions->componentEnvironment : NULL;
    if (instanceName == NULL || instanceName[0] == '\0') {
        model_log_error(&tmp.m, "%s: instanceName must not be empty", f);
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        model_log_error(&tmp.m, "%s: fmuType = %d, but this FMU supports co-simulation (%d) "
                        "only", f, (int)fmuType, (int)fmi2CoSimulation);
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, MODEL_GUID) != 0) {
        model_log_error(&tmp.m, "%s: GUID '%s' does not match this binary's '%s'", f,
                        fmuGUID ? fmuGUID : "(null)", MODEL_GUID);
        return NULL;
    }
    return cs_instantiate(&tmp.m, sizeof(tmp), f, loggingOn ? true : false);
}

void fmi2FreeInstance(fmi2Component c) {
    /* FMI 2.0 allows freeing in every state but fatal; free anyway, never leak. */
    cs_free_instance((ModelInstance *)c);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    CHECK_STATE(c, "fmi2SetDebugLogging", MASK_ANY_BUT_FATAL);
    /* nCategories == 0 means all categories (FMI 2.0 §2.1.5) */
    return STATUS(cs_set_debug_logging(m, "fmi2SetDebugLogging", loggingOn ? true : false,
                                       nCategories, categories));
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    CHECK_STATE(c, "fmi2SetupExperiment", STATE_INSTANTIATED);
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    return STATUS(cs_set_start_time(m, "fmi2SetupExperiment", startTime));
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    CHECK_STATE(c, "fmi2EnterInitializationMode", STATE_INSTANTIATED);
    m->state = STATE_INITIALIZATION_MODE;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    CHECK_STATE(c, "fmi2ExitInitializationMode", STATE_INITIALIZATION_MODE);
    return STATUS(cs_exit_initialization_mode(m, "fmi2ExitInitializationMode"));
}

fmi2Status fmi2Terminate(fmi2Component c) {
    CHECK_STATE(c, "fmi2Terminate", STATE_STEP_COMPLETE | STATE_STEP_FAILED);
    m->state = STATE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    CHECK_STATE(c, "fmi2Reset", MASK_FREE);
    cs_reset(m);
    return fmi2OK;
}

/* ------------------------------------------------------------------ values */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    CHECK_STATE(c, "fmi2GetReal", MASK_GET);
    return STATUS(cs_get_values(m, "fmi2GetReal", vr, nvr, value, VAR_REAL));
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    CHECK_STATE(c, "fmi2GetInteger", MASK_GET);
    return STATUS(cs_get_values(m, "fmi2GetInteger", vr, nvr, value, VAR_INTEGER));
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    CHECK_STATE(c, "fmi2GetBoolean", MASK_GET);
    return STATUS(cs_get_values(m, "fmi2GetBoolean", vr, nvr, value, VAR_BOOLEAN));
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    CHECK_STATE(c, "fmi2GetString", MASK_GET);
    (void)vr;
    (void)value;
    if (nvr == 0) return fmi2OK;
    cs_fail(m, "fmi2GetString: this model has no String variables");
    return fmi2Error;
}

/* Setting follows FMI 2.0 §4.2.4 and §2.2.7: inputs and parameters before initialization,
 * inputs and tunable parameters in step mode. */

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    CHECK_STATE(c, "fmi2SetReal", MASK_SET);
    return STATUS(cs_set_values(m, "fmi2SetReal", vr, nvr, value, VAR_REAL));
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    CHECK_STATE(c, "fmi2SetInteger", MASK_SET);
    return STATUS(cs_set_values(m, "fmi2SetInteger", vr, nvr, value, VAR_INTEGER));
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    CHECK_STATE(c, "fmi2SetBoolean", MASK_SET);
    return STATUS(cs_set_values(m, "fmi2SetBoolean", vr, nvr, value, VAR_BOOLEAN));
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    CHECK_STATE(c, "fmi2SetString", MASK_SET);
    (void)vr;
    (void)value;
    if (nvr == 0) return fmi2OK;
    cs_fail(m, "fmi2SetString: this model has no String variables");
    return fmi2Error;
}

/* ------------------------------------------------------------------ unsupported */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    (void)FMUstate;
    NOT_SUPPORTED(c, "fmi2GetFMUstate", MASK_FREE, "canGetAndSetFMUstate=false");
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    (void)FMUstate;
    NOT_SUPPORTED(c, "fmi2SetFMUstate", MASK_FREE, "canGetAndSetFMUstate=false");
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    (void)FMUstate;
    NOT_SUPPORTED(c, "fmi2FreeFMUstate", MASK_FREE, "canGetAndSetFMUstate=false");
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    (void)FMUstate;
    (void)size;
    NOT_SUPPORTED(c, "fmi2SerializedFMUstateSize", MASK_FREE, "canSerializeFMUstate=false");
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serialized[],
                                 size_t size) {
    (void)FMUstate;
    (void)serialized;
    (void)size;
    NOT_SUPPORTED(c, "fmi2SerializeFMUstate", MASK_FREE, "canSerializeFMUstate=false");
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serialized[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    (void)serialized;
    (void)size;
    (void)FMUstate;
    NOT_SUPPORTED(c, "fmi2DeSerializeFMUstate", MASK_FREE, "canSerializeFMUstate=false");
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown[],
                                        size_t nUnknown, const fmi2ValueReference vKnown[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    (void)vUnknown;
    (void)nUnknown;
    (void)vKnown;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    NOT_SUPPORTED(c, "fmi2GetDirectionalDerivative", MASK_GET,
                  "providesDirectionalDerivative=false");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    NOT_SUPPORTED(c, "fmi2SetRealInputDerivatives", MASK_SET, "canInterpolateInputs=false");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    NOT_SUPPORTED(c, "fmi2GetRealOutputDerivatives",
                  STATE_STEP_COMPLETE | STATE_STEP_FAILED | STATE_STEP_CANCELED |
                      STATE_TERMINATED | STATE_ERROR,
                  "maxOutputDerivativeOrder=0");
}

/* ------------------------------------------------------------------ stepping */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentCommunicationPoint) {
    CHECK_STATE(c, "fmi2DoStep", STATE_STEP_COMPLETE);
    (void)noSetFMUStatePriorToCurrentCommunicationPoint;
    return STATUS(cs_do_step(m, "fmi2DoStep", currentCommunicationPoint, communicationStepSize));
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
