/* Shared FMI 3.0 co-simulation glue for every plant FMU of this project.
 *
 * The FMI 3.0 twin of fmi2_glue.c over the same model API (model.h) and the same shared core
 * (cs_core.c): the plants' model.c, the drive firmware, the generated variable tables and the
 * core's tick clock, doStep loop and fixed-step classic RK4 integrator are compiled
 * unchanged, so an FMI 3.0 FMU steps bit for bit like its FMI 2.0 twin.
 *
 * What differs from FMI 2.0 is only the interface, which stays here:
 *   - fmi3InstantiateCoSimulation checks the instantiationToken (the content-hash GUID);
 *     event mode and intermediate updates are not offered (hasEventMode="false");
 *   - the start time comes with fmi3EnterInitializationMode (no fmi3SetupExperiment);
 *   - Real variables are Float64, Integer ones Int32, Boolean ones fmi3Boolean (bool), which
 *     the glue converts to and from the model's int-sized fmi2Boolean members;
 *   - the independent variable "time" (s, TIME_VR) is served by the glue, read-only;
 *   - get and set calls carry nValues, one value per (scalar) variable;
 *   - log messages go to the fmi3LogMessageCallback as plain text.
 * Every misuse returns fmi3Error with a logged message naming the offending call or value;
 * the instance then enters the error state (only get, reset and free remain). Functions of
 * other interface types (model exchange, scheduled execution) and of capabilities this FMU
 * does not declare (FMU state, derivatives, clocks, configuration mode) return fmi3Error. */
#include <stdio.h>
#include <string.h>

#include "cs_core.h"
#include "fmi3Functions.h"

#define MESSAGE_LENGTH 1024

/* Value reference of the independent variable "time" in modelDescription.xml (the build
 * refuses a table that uses it). */
#define TIME_VR 0u

/* The core passes the model's types through: fmi3Float64 arrays as fmi2Real, fmi3Int32 as
 * fmi2Integer, fmi3ValueReference as fmi2ValueReference; they must have the same size. */
typedef char fmi2Real_is_fmi3Float64[sizeof(fmi2Real) == sizeof(fmi3Float64) ? 1 : -1];
typedef char fmi2Integer_is_fmi3Int32[sizeof(fmi2Integer) == sizeof(fmi3Int32) ? 1 : -1];
typedef char fmi2ValueReference_is_fmi3ValueReference
    [sizeof(fmi2ValueReference) == sizeof(fmi3ValueReference) ? 1 : -1];

/* Masks of the states in which each call is allowed (FMI 3.0 co-simulation state machine
 * without event mode; STATE_STEP_COMPLETE is the Step Mode). */
#define MASK_GET (STATE_INITIALIZATION_MODE | STATE_STEP_COMPLETE | STATE_TERMINATED | STATE_ERROR)
#define MASK_SET (STATE_INSTANTIATED | STATE_INITIALIZATION_MODE | STATE_STEP_COMPLETE)
#define MASK_ANY_BUT_FATAL                                                                \
    (STATE_INSTANTIATED | STATE_INITIALIZATION_MODE | STATE_STEP_COMPLETE |              \
     STATE_TERMINATED | STATE_ERROR)

/* An FMI 3.0 instance: the model's instance (first, so the model's ModelInstance pointer
 * is also a pointer to this) and the FMI 3.0 logger. */
typedef struct {
    ModelInstance m;
    fmi3LogMessageCallback log_message;
    fmi3InstanceEnvironment environment;
} Instance3;

/* The status of a core call: fmi3OK, or fmi3Error when it was refused (and logged). */
#define STATUS(ok) ((ok) ? fmi3OK : fmi3Error)

/* The value references of a get or set call as the core takes them. */
#define VRS(vr) ((const fmi2ValueReference *)(vr))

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

/* ------------------------------------------------------------------ glue hooks */

void glue_log(const ModelInstance *m, bool error, const char *category, const char *format,
              va_list args) {
    const Instance3 *inst = (const Instance3 *)m;
    char buffer[MESSAGE_LENGTH];
    if (inst == NULL || inst->log_message == NULL) return;
    vsnprintf(buffer, sizeof(buffer), format, args);
    /* FMI 3.0 messages are plain text (no printf format), so '%' needs no escaping. */
    inst->log_message(inst->environment, error ? fmi3Error : fmi3OK, category, buffer);
}

const char *glue_state_name(ModelState s) {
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

bool glue_get_own_real(const ModelInstance *m, fmi2ValueReference vr, fmi2Real *value) {
    if (vr != TIME_VR) return false;
    *value = current_time(m);
    return true;
}

void glue_refuse_reference(ModelInstance *m, const char *f, fmi2ValueReference vr,
                           VariableType type, bool set) {
    const VariableInfo *info = cs_variable(vr);
    if (vr == TIME_VR && type == VAR_REAL && set) {
        cs_fail(m, "%s: time (vr %u) is the independent variable and cannot be set", f,
                (unsigned)vr);
    } else if (vr == TIME_VR) {
        cs_fail(m, "%s: time (vr %u) is Float64, not %s", f, (unsigned)vr, type_name_of(type));
    } else if (info == NULL) {
        cs_fail(m, "%s: unknown value reference %u", f, (unsigned)vr);
    } else {
        cs_fail(m, "%s: variable %s (vr %u) is %s, not %s", f, info->name, (unsigned)vr,
                type_name_of(info->type), type_name_of(type));
    }
}

void glue_put_boolean(void *values, size_t i, fmi2Boolean value) {
    ((fmi3Boolean *)values)[i] = value ? fmi3True : fmi3False;
}

fmi2Boolean glue_take_boolean(const void *values, size_t i) {
    return ((const fmi3Boolean *)values)[i] ? fmi2True : fmi2False;
}

/* Check that function f may be called now; log and fail otherwise (a NULL instance
 * without logging). */
#define CHECK_STATE(c, f, mask)                                                           \
    ModelInstance *m = (ModelInstance *)(c);                                              \
    if (!cs_check_state(m, f, mask)) return fmi3Error

/* The body of a function this FMU does not provide: state check, then a logged error. */
#define NOT_SUPPORTED(c, f, why)                                                          \
    CHECK_STATE(c, f, MASK_ANY_BUT_FATAL);                                                \
    cs_fail(m, "%s is not supported (%s)", f, why);                                       \
    return fmi3Error

/* ------------------------------------------------------------------ lifecycle */

const char *fmi3GetVersion(void) { return fmi3Version; }

/* The instance that logs for an instantiate call until there is a real one. */
static void init_proto(Instance3 *tmp, fmi3String instanceName,
                       fmi3InstanceEnvironment instanceEnvironment,
                       fmi3LogMessageCallback logMessage) {
    memset(tmp, 0, sizeof(*tmp));
    tmp->m.instance_name = (char *)(instanceName ? instanceName : "?");
    tmp->log_message = logMessage;
    tmp->environment = instanceEnvironment;
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    Instance3 tmp;
    const char *f = "fmi3InstantiateCoSimulation";
    (void)resourcePath;
    (void)visible;
    (void)earlyReturnAllowed; /* never returns early: mightReturnEarlyFromDoStep="false" */
    (void)requiredIntermediateVariables;
    (void)intermediateUpdate;
    init_proto(&tmp, instanceName, instanceEnvironment, logMessage);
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
    if (MODEL_VR_INDEX[TIME_VR] >= 0) {
        model_log_error(&tmp.m, "%s: value reference %u of 'time' is used by '%s'", f,
                        TIME_VR, MODEL_VARIABLE_INFO[MODEL_VR_INDEX[TIME_VR]].name);
        return NULL;
    }
    return cs_instantiate(&tmp.m, sizeof(tmp), f, loggingOn ? true : false);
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
    init_proto(&tmp, instanceName, instanceEnvironment, logMessage);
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
    init_proto(&tmp, instanceName, instanceEnvironment, logMessage);
    model_log_error(&tmp.m, "fmi3InstantiateScheduledExecution: this FMU supports "
                    "co-simulation only");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) { cs_free_instance((ModelInstance *)instance); }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    CHECK_STATE(instance, "fmi3SetDebugLogging", MASK_ANY_BUT_FATAL);
    return STATUS(cs_set_debug_logging(m, "fmi3SetDebugLogging", loggingOn ? true : false,
                                       nCategories, categories));
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    CHECK_STATE(instance, "fmi3EnterInitializationMode", STATE_INSTANTIATED);
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (!cs_set_start_time(m, "fmi3EnterInitializationMode", startTime)) return fmi3Error;
    m->state = STATE_INITIALIZATION_MODE;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    CHECK_STATE(instance, "fmi3ExitInitializationMode", STATE_INITIALIZATION_MODE);
    /* no event mode: straight into Step Mode */
    return STATUS(cs_exit_initialization_mode(m, "fmi3ExitInitializationMode"));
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
    cs_reset(m);
    return fmi3OK;
}

/* ------------------------------------------------------------------ values */

/* The FMI 3.0 checks of a get or set call, before the core's: the arguments, then one value
 * per scalar variable (nValues). */
static bool check_call(ModelInstance *m, const char *f, const fmi3ValueReference vr[],
                       size_t nvr, const void *values, size_t n_values) {
    if (nvr > 0 && (vr == NULL || values == NULL)) return cs_fail(m, "%s: NULL argument", f);
    if (n_values != nvr) {
        return cs_fail(m, "%s: nValues = %u, but %u value references of scalar variables", f,
                       (unsigned)n_values, (unsigned)nvr);
    }
    return true;
}

static fmi3Status get_values(fmi3Instance instance, const char *f, const fmi3ValueReference vr[],
                             size_t nvr, void *values, size_t n_values, VariableType type) {
    CHECK_STATE(instance, f, MASK_GET);
    if (!check_call(m, f, vr, nvr, values, n_values)) return fmi3Error;
    return STATUS(cs_get_values(m, f, VRS(vr), nvr, values, type));
}

static fmi3Status set_values(fmi3Instance instance, const char *f, const fmi3ValueReference vr[],
                             size_t nvr, const void *values, size_t n_values,
                             VariableType type) {
    CHECK_STATE(instance, f, MASK_SET);
    if (!check_call(m, f, vr, nvr, values, n_values)) return fmi3Error;
    return STATUS(cs_set_values(m, f, VRS(vr), nvr, values, type));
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
    const VariableInfo *info;
    CHECK_STATE(instance, f, mask);
    if (nvr == 0) return fmi3OK;
    if (vr == NULL) {
        cs_fail(m, "%s: NULL argument", f);
    } else if (vr[0] == TIME_VR) {
        cs_fail(m, "%s: time (vr %u) is Float64, not %s", f, (unsigned)vr[0], type_name);
    } else if ((info = cs_variable(vr[0])) != NULL) {
        cs_fail(m, "%s: variable %s (vr %u) is %s, not %s (this model has no %s variables)", f,
                info->name, (unsigned)vr[0], type_name_of(info->type), type_name, type_name);
    } else {
        cs_fail(m, "%s: unknown value reference %u", f, (unsigned)vr[0]);
    }
    return fmi3Error;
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

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    CHECK_STATE(instance, "fmi3DoStep", STATE_STEP_COMPLETE);
    (void)noSetFMUStatePriorToCurrentPoint;
    /* No events, never asks to end the simulation, never returns early. */
    if (eventHandlingNeeded != NULL) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation != NULL) *terminateSimulation = fmi3False;
    if (earlyReturn != NULL) *earlyReturn = fmi3False;
    if (lastSuccessfulTime != NULL) *lastSuccessfulTime = current_time(m);
    if (!cs_do_step(m, "fmi3DoStep", currentCommunicationPoint, communicationStepSize)) {
        return fmi3Error;
    }
    if (lastSuccessfulTime != NULL) *lastSuccessfulTime = current_time(m);
    return fmi3OK;
}
