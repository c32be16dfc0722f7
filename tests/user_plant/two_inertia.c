/*
 * two_inertia.c -- a two-inertia torsional feed drive (motor -- elastic ballscrew -- table),
 * torque in, as an FMI 2.0 Co-Simulation FMU.
 *
 * This is a *user's* FMU: model and FMI glue are hand-written here in the style of the Modelica
 * Reference FMUs (a state machine with call masks, one instance struct, copyable model data)
 * and share nothing with the project's own FMU build (fmus/).  It only needs the standard FMI
 * 2.0 headers (fmi2Functions.h, fmi2FunctionTypes.h, fmi2TypesPlatform.h) and a config.h that
 * defines
 *
 *   MODEL_GUID   the guid of modelDescription.xml (a string literal)
 *   N_AXES       1: one axis, variables motor.tau, table.s, J_motor, ...
 *                2: an X-Y table of two independent axes, variables x.motor.tau, y.table.s, ...
 *
 * Model of one axis (states phi_m, w_m, phi_L, w_L; r = lead / (2 pi)):
 *
 *   J_m dw_m/dt = tau - k (phi_m - phi_L) - d (w_m - w_L) - b_m w_m
 *   J_L dw_L/dt = k (phi_m - phi_L) + d (w_m - w_L) - b_L w_L - F r
 *   s = r phi_L,  v = r w_L,  a = r dw_L/dt
 *
 * fmi2DoStep integrates with the classical fixed-step RK4 and the inputs held over the step
 * (zero-order hold).  Any communication step size h > 0 is accepted: it is split into
 * n = ceil(h / H_MAX) equal sub-steps h / n <= H_MAX = 10 us (12.5 -> 13 sub-steps for 125 us,
 * 100 for 1 ms).  Time is never accumulated from sub-steps: after a step the FMU time is
 * currentCommunicationPoint + h, and a communication point that does not match the FMU time
 * is refused.  The number of sub-steps of the last step is the local Integer solver.nSubSteps.
 *
 * Value references (Real): 0 time; axis i (0 = the single axis or x, 1 = y) uses
 * 1 + 20 i + offset with the offsets of enum AxisVariable below.  Integer: 100 solver.nSubSteps.
 */

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "config.h"
#include "fmi2Functions.h"

#ifndef MODEL_GUID
#error "config.h must define MODEL_GUID"
#endif
#ifndef N_AXES
#define N_AXES 1
#endif
#if N_AXES != 1 && N_AXES != 2
#error "N_AXES must be 1 or 2"
#endif

#define H_MAX 1.0e-5 /* largest internal RK4 step [s] */
#define TWO_PI 6.283185307179586476925286766559
#define MAX_SUB_STEPS 2000000000.0

/* ------------------------------------------------------------------------------------------ */
/* Variables                                                                                  */
/* ------------------------------------------------------------------------------------------ */

#define VR_TIME 0
#define VR_AXIS_BASE 1
#define VR_AXIS_STRIDE 20
#define VR_N_SUB_STEPS 100 /* Integer */

typedef enum {
    AV_TAU = 0, /* motor.tau   input      N.m   */
    AV_F,       /* table.F     input      N     */
    AV_PHI,     /* motor.phi   output     rad   */
    AV_W,       /* motor.w     output     rad/s */
    AV_S,       /* table.s     output     m     */
    AV_V,       /* table.v     output     m/s   */
    AV_A,       /* table.a     output     m/s2  */
    AV_J_MOTOR, /* parameters (fixed)           */
    AV_J_LOAD,
    AV_K_SHAFT,
    AV_D_SHAFT,
    AV_B_MOTOR,
    AV_B_LOAD,
    AV_LEAD,
    AV_COUNT
} AxisVariable;

typedef struct {
    /* parameters */
    double J_motor, J_load, k_shaft, d_shaft, b_motor, b_load, lead;
    /* inputs */
    double tau, F;
    /* states: phi_m, w_m, phi_L, w_L */
    double x[4];
} Axis;

/* Everything that makes up the simulation state; plain data, so it can be copied and
 * serialized byte for byte (fmi2GetFMUstate / fmi2SerializeFMUstate). */
typedef struct {
    double time;
    int nSubSteps;
    int modelState;
    Axis axis[N_AXES];
} ModelData;

/* defaults: the textbook ballscrew for the single axis and X; a lighter table for Y */
static const double DEFAULTS[2][7] = {
    /* J_motor     J_load      k_shaft  d_shaft  b_motor  b_load  lead */
    {5.0853e-4, 2.6274e-4, 418.15, 0.0121, 0.0, 0.0, 0.020},
    {5.0853e-4, 1.8e-4, 418.15, 0.0121, 0.0, 0.0, 0.020},
};

static void setStartValues(ModelData *m) {
    int i;
    memset(m->axis, 0, sizeof(m->axis));
    for (i = 0; i < N_AXES; i++) {
        Axis *a = &m->axis[i];
        a->J_motor = DEFAULTS[i][0];
        a->J_load = DEFAULTS[i][1];
        a->k_shaft = DEFAULTS[i][2];
        a->d_shaft = DEFAULTS[i][3];
        a->b_motor = DEFAULTS[i][4];
        a->b_load = DEFAULTS[i][5];
        a->lead = DEFAULTS[i][6];
    }
    m->nSubSteps = 0;
}

/* ------------------------------------------------------------------------------------------ */
/* Model equations                                                                            */
/* ------------------------------------------------------------------------------------------ */

static void derivatives(const Axis *a, const double x[4], double dx[4]) {
    const double r = a->lead / TWO_PI;
    const double shaft = a->k_shaft * (x[0] - x[2]) + a->d_shaft * (x[1] - x[3]);
    dx[0] = x[1];
    dx[1] = (a->tau - shaft - a->b_motor * x[1]) / a->J_motor;
    dx[2] = x[3];
    dx[3] = (shaft - a->b_load * x[3] - a->F * r) / a->J_load;
}

static void rk4Step(Axis *a, double h) {
    double k1[4], k2[4], k3[4], k4[4], y[4];
    int j;
    derivatives(a, a->x, k1);
    for (j = 0; j < 4; j++) y[j] = a->x[j] + 0.5 * h * k1[j];
    derivatives(a, y, k2);
    for (j = 0; j < 4; j++) y[j] = a->x[j] + 0.5 * h * k2[j];
    derivatives(a, y, k3);
    for (j = 0; j < 4; j++) y[j] = a->x[j] + h * k3[j];
    derivatives(a, y, k4);
    for (j = 0; j < 4; j++) a->x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
}

static double axisOutput(const Axis *a, int offset) {
    const double r = a->lead / TWO_PI;
    double dx[4];
    switch (offset) {
    case AV_PHI: return a->x[0];
    case AV_W: return a->x[1];
    case AV_S: return r * a->x[2];
    case AV_V: return r * a->x[3];
    case AV_A: derivatives(a, a->x, dx); return r * dx[3];
    default: return 0.0;
    }
}

static double *axisSlot(Axis *a, int offset) {
    switch (offset) {
    case AV_TAU: return &a->tau;
    case AV_F: return &a->F;
    case AV_J_MOTOR: return &a->J_motor;
    case AV_J_LOAD: return &a->J_load;
    case AV_K_SHAFT: return &a->k_shaft;
    case AV_D_SHAFT: return &a->d_shaft;
    case AV_B_MOTOR: return &a->b_motor;
    case AV_B_LOAD: return &a->b_load;
    case AV_LEAD: return &a->lead;
    default: return NULL;
    }
}

/* ------------------------------------------------------------------------------------------ */
/* Instance and state machine                                                                 */
/* ------------------------------------------------------------------------------------------ */

typedef enum {
    StartAndEnd = 1 << 0,
    Instantiated = 1 << 1,
    InitializationMode = 1 << 2,
    StepComplete = 1 << 3,
    Terminated = 1 << 4,
    Error = 1 << 5,
    Fatal = 1 << 6
} ModelState;

/* the states in which each function may be called (FMI 2.0.x, section 4.2.4) */
#define MASK_fmi2SetupExperiment (Instantiated)
#define MASK_fmi2EnterInitializationMode (Instantiated)
#define MASK_fmi2ExitInitializationMode (InitializationMode)
#define MASK_fmi2Terminate (StepComplete)
#define MASK_fmi2Reset (Instantiated | InitializationMode | StepComplete | Terminated | Error)
#define MASK_fmi2GetReal (InitializationMode | StepComplete | Terminated | Error)
#define MASK_fmi2SetReal (Instantiated | InitializationMode | StepComplete)
#define MASK_fmi2SetParameter (Instantiated | InitializationMode)
#define MASK_fmi2GetFMUstate (Instantiated | InitializationMode | StepComplete | Terminated | Error)
#define MASK_fmi2SetFMUstate (Instantiated | InitializationMode | StepComplete | Terminated | Error)
#define MASK_fmi2DoStep (StepComplete)
#define MASK_fmi2GetStatus (StepComplete | Terminated | Error)

typedef struct {
    ModelData m;
    double startTime;
    fmi2Boolean loggingOn;
    fmi2String instanceName;
    fmi2CallbackFunctions cb;
} Instance;

static void logMessage(const Instance *S, fmi2Status status, fmi2String category,
                       const char *fmt, ...) {
    char message[512], escaped[1024];
    size_t i, j;
    va_list args;
    if (!S || !S->cb.logger) return;
    if (!S->loggingOn && status < fmi2Error) return;
    va_start(args, fmt);
    vsnprintf(message, sizeof(message), fmt, args);
    va_end(args);
    /* the message is a format string for the logger: escape '%' */
    for (i = 0, j = 0; message[i] && j + 2 < sizeof(escaped); i++) {
        if (message[i] == '%') escaped[j++] = '%';
        escaped[j++] = message[i];
    }
    escaped[j] = '\0';
    S->cb.logger(S->cb.componentEnvironment, S->instanceName, status, category, escaped);
}

static int invalidState(Instance *S, const char *f, int mask) {
    if (!S) return 1;
    if (!(S->m.modelState & mask)) {
        logMessage(S, fmi2Error, "logStatusError", "%s: illegal call sequence (state %d).", f,
                   S->m.modelState);
        return 1;
    }
    return 0;
}

static int nullPointer(Instance *S, const char *f, const char *arg, const void *p) {
    if (!p) {
        logMessage(S, fmi2Error, "logStatusError", "%s: invalid argument %s = NULL.", f, arg);
        return 1;
    }
    return 0;
}

/* split a Real value reference into (axis, offset); returns 0 if it is no axis variable */
static int axisOf(fmi2ValueReference vr, int *axis, int *offset) {
    if (vr < VR_AXIS_BASE) return 0;
    vr -= VR_AXIS_BASE;
    *axis = (int)(vr / VR_AXIS_STRIDE);
    *offset = (int)(vr % VR_AXIS_STRIDE);
    return *axis < N_AXES && *offset < AV_COUNT;
}

static int parametersValid(Instance *S) {
    int i;
#if N_AXES == 1
    static const char *prefix[1] = {""};
#else
    static const char *prefix[2] = {"x.", "y."};
#endif
    for (i = 0; i < N_AXES; i++) {
        const Axis *a = &S->m.axis[i];
        const char *bad = NULL;
        if (!(a->J_motor > 0.0) || !isfinite(a->J_motor)) bad = "J_motor";
        else if (!(a->J_load > 0.0) || !isfinite(a->J_load)) bad = "J_load";
        else if (!(a->k_shaft >= 0.0) || !isfinite(a->k_shaft)) bad = "k_shaft";
        else if (!(a->d_shaft >= 0.0) || !isfinite(a->d_shaft)) bad = "d_shaft";
        else if (!(a->b_motor >= 0.0) || !isfinite(a->b_motor)) bad = "b_motor";
        else if (!(a->b_load >= 0.0) || !isfinite(a->b_load)) bad = "b_load";
        else if (!(a->lead > 0.0) || !isfinite(a->lead)) bad = "lead";
        if (bad) {
            logMessage(S, fmi2Error, "logStatusError",
                       "fmi2ExitInitializationMode: parameter %s%s out of range.", prefix[i], bad);
            return 0;
        }
    }
    return 1;
}

/* ------------------------------------------------------------------------------------------ */
/* FMI 2.0 common functions                                                                   */
/* ------------------------------------------------------------------------------------------ */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    Instance *S = (Instance *)c;
    (void)nCategories;
    (void)categories;
    if (!S) return fmi2Error;
    S->loggingOn = loggingOn;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    Instance *S;
    char *name;
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions || !functions->allocateMemory || !functions->freeMemory) return NULL;
    if (!instanceName || !instanceName[0]) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, "?", fmi2Error, "logStatusError",
                              "fmi2Instantiate: missing instance name.");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error,
                              "logStatusError",
                              "fmi2Instantiate: this FMU supports Co-Simulation only.");
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, MODEL_GUID) != 0) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error,
                              "logStatusError", "fmi2Instantiate: wrong GUID, expected "
                              MODEL_GUID ".");
        return NULL;
    }
    S = (Instance *)functions->allocateMemory(1, sizeof(Instance));
    name = (char *)functions->allocateMemory(strlen(instanceName) + 1, 1);
    if (!S || !name) {
        if (S) functions->freeMemory(S);
        if (name) functions->freeMemory(name);
        return NULL;
    }
    strcpy(name, instanceName);
    memset(S, 0, sizeof(Instance));
    S->cb = *functions;
    S->instanceName = name;
    S->loggingOn = loggingOn;
    S->startTime = 0.0;
    S->m.time = 0.0;
    S->m.modelState = Instantiated;
    setStartValues(&S->m);
    logMessage(S, fmi2OK, "logAll", "fmi2Instantiate: %d axis/axes, guid %s.", N_AXES, MODEL_GUID);
    return S;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *S = (Instance *)c;
    fmi2CallbackFreeMemory freeMemory;
    if (!S) return;
    freeMemory = S->cb.freeMemory;
    freeMemory((void *)S->instanceName);
    freeMemory(S);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    Instance *S = (Instance *)c;
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (invalidState(S, "fmi2SetupExperiment", MASK_fmi2SetupExperiment)) return fmi2Error;
    if (!isfinite(startTime)) {
        logMessage(S, fmi2Error, "logStatusError", "fmi2SetupExperiment: startTime not finite.");
        return fmi2Error;
    }
    S->startTime = startTime;
    S->m.time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Instance *S = (Instance *)c;
    if (invalidState(S, "fmi2EnterInitializationMode", MASK_fmi2EnterInitializationMode))
        return fmi2Error;
    S->m.time = S->startTime;
    S->m.modelState = InitializationMode;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Instance *S = (Instance *)c;
    int i;
    if (invalidState(S, "fmi2ExitInitializationMode", MASK_fmi2ExitInitializationMode))
        return fmi2Error;
    if (!parametersValid(S)) return fmi2Error;
    for (i = 0; i < N_AXES; i++) memset(S->m.axis[i].x, 0, sizeof(S->m.axis[i].x));
    S->m.nSubSteps = 0;
    S->m.modelState = StepComplete;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    Instance *S = (Instance *)c;
    if (invalidState(S, "fmi2Terminate", MASK_fmi2Terminate)) return fmi2Error;
    S->m.modelState = Terminated;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    Instance *S = (Instance *)c;
    if (invalidState(S, "fmi2Reset", MASK_fmi2Reset)) return fmi2Error;
    S->startTime = 0.0;
    S->m.time = 0.0;
    S->m.modelState = Instantiated;
    setStartValues(&S->m);
    return fmi2OK;
}

/* ------------------------------------------------------------------------------------------ */
/* Getting and setting variable values                                                        */
/* ------------------------------------------------------------------------------------------ */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    Instance *S = (Instance *)c;
    size_t i;
    if (invalidState(S, "fmi2GetReal", MASK_fmi2GetReal)) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    if (nullPointer(S, "fmi2GetReal", "vr[]", vr) || nullPointer(S, "fmi2GetReal", "value[]", value))
        return fmi2Error;
    for (i = 0; i < nvr; i++) {
        int axis, offset;
        if (vr[i] == VR_TIME) {
            value[i] = S->m.time;
        } else if (axisOf(vr[i], &axis, &offset)) {
            Axis *a = &S->m.axis[axis];
            double *slot = axisSlot(a, offset);
            value[i] = slot ? *slot : axisOutput(a, offset);
        } else {
            logMessage(S, fmi2Error, "logStatusError", "fmi2GetReal: unknown value reference %u.",
                       (unsigned)vr[i]);
            return fmi2Error;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    Instance *S = (Instance *)c;
    size_t i;
    if (invalidState(S, "fmi2SetReal", MASK_fmi2SetReal)) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    if (nullPointer(S, "fmi2SetReal", "vr[]", vr) || nullPointer(S, "fmi2SetReal", "value[]", value))
        return fmi2Error;
    for (i = 0; i < nvr; i++) {
        int axis, offset;
        double *slot;
        if (!axisOf(vr[i], &axis, &offset) || !(slot = axisSlot(&S->m.axis[axis], offset))) {
            logMessage(S, fmi2Error, "logStatusError",
                       "fmi2SetReal: value reference %u is unknown or cannot be set.",
                       (unsigned)vr[i]);
            return fmi2Error;
        }
        if (offset >= AV_J_MOTOR && !(S->m.modelState & MASK_fmi2SetParameter)) {
            logMessage(S, fmi2Error, "logStatusError",
                       "fmi2SetReal: parameter (value reference %u) is fixed after "
                       "initialization.", (unsigned)vr[i]);
            return fmi2Error;
        }
        if (!isfinite(value[i])) {
            logMessage(S, fmi2Error, "logStatusError",
                       "fmi2SetReal: value for value reference %u is not finite.",
                       (unsigned)vr[i]);
            return fmi2Error;
        }
        *slot = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    Instance *S = (Instance *)c;
    size_t i;
    if (invalidState(S, "fmi2GetInteger", MASK_fmi2GetReal)) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    if (nullPointer(S, "fmi2GetInteger", "vr[]", vr) ||
        nullPointer(S, "fmi2GetInteger", "value[]", value))
        return fmi2Error;
    for (i = 0; i < nvr; i++) {
        if (vr[i] != VR_N_SUB_STEPS) {
            logMessage(S, fmi2Error, "logStatusError",
                       "fmi2GetInteger: unknown value reference %u.", (unsigned)vr[i]);
            return fmi2Error;
        }
        value[i] = S->m.nSubSteps;
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    Instance *S = (Instance *)c;
    (void)vr;
    (void)value;
    if (!S) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    logMessage(S, fmi2Error, "logStatusError", "fmi2SetInteger: no settable Integer variables.");
    return fmi2Error;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    Instance *S = (Instance *)c;
    (void)vr;
    (void)value;
    if (!S) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    logMessage(S, fmi2Error, "logStatusError", "fmi2GetBoolean: no Boolean variables.");
    return fmi2Error;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    Instance *S = (Instance *)c;
    (void)vr;
    (void)value;
    if (!S) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    logMessage(S, fmi2Error, "logStatusError", "fmi2SetBoolean: no Boolean variables.");
    return fmi2Error;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    Instance *S = (Instance *)c;
    (void)vr;
    (void)value;
    if (!S) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    logMessage(S, fmi2Error, "logStatusError", "fmi2GetString: no String variables.");
    return fmi2Error;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    Instance *S = (Instance *)c;
    (void)vr;
    (void)value;
    if (!S) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    logMessage(S, fmi2Error, "logStatusError", "fmi2SetString: no String variables.");
    return fmi2Error;
}

/* ------------------------------------------------------------------------------------------ */
/* FMU state                                                                                  */
/* ------------------------------------------------------------------------------------------ */

#define STATE_MAGIC "TWOINRT1"

typedef struct {
    char magic[8];
    unsigned int nAxes;
    unsigned int size;
    ModelData m;
} SerializedState;

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Instance *S = (Instance *)c;
    ModelData *copy;
    if (invalidState(S, "fmi2GetFMUstate", MASK_fmi2GetFMUstate)) return fmi2Error;
    if (nullPointer(S, "fmi2GetFMUstate", "FMUstate", FMUstate)) return fmi2Error;
    copy = (ModelData *)*FMUstate;
    if (!copy) {
        copy = (ModelData *)S->cb.allocateMemory(1, sizeof(ModelData));
        if (!copy) {
            logMessage(S, fmi2Error, "logStatusError", "fmi2GetFMUstate: out of memory.");
            return fmi2Error;
        }
    }
    memcpy(copy, &S->m, sizeof(ModelData));
    *FMUstate = copy;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    Instance *S = (Instance *)c;
    if (invalidState(S, "fmi2SetFMUstate", MASK_fmi2SetFMUstate)) return fmi2Error;
    if (nullPointer(S, "fmi2SetFMUstate", "FMUstate", FMUstate)) return fmi2Error;
    memcpy(&S->m, FMUstate, sizeof(ModelData));
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Instance *S = (Instance *)c;
    if (!S) return fmi2Error;
    if (!FMUstate || !*FMUstate) return fmi2OK;
    S->cb.freeMemory(*FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    Instance *S = (Instance *)c;
    (void)FMUstate;
    if (!S) return fmi2Error;
    if (nullPointer(S, "fmi2SerializedFMUstateSize", "size", size)) return fmi2Error;
    *size = sizeof(SerializedState);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size) {
    Instance *S = (Instance *)c;
    SerializedState s;
    if (!S) return fmi2Error;
    if (nullPointer(S, "fmi2SerializeFMUstate", "FMUstate", FMUstate) ||
        nullPointer(S, "fmi2SerializeFMUstate", "serializedState", serializedState))
        return fmi2Error;
    if (size < sizeof(SerializedState)) {
        logMessage(S, fmi2Error, "logStatusError", "fmi2SerializeFMUstate: buffer too small.");
        return fmi2Error;
    }
    memset(&s, 0, sizeof(s));
    memcpy(s.magic, STATE_MAGIC, sizeof(s.magic));
    s.nAxes = N_AXES;
    s.size = (unsigned int)sizeof(SerializedState);
    memcpy(&s.m, FMUstate, sizeof(ModelData));
    memcpy(serializedState, &s, sizeof(s));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate) {
    Instance *S = (Instance *)c;
    SerializedState s;
    ModelData *copy;
    if (!S) return fmi2Error;
    if (nullPointer(S, "fmi2DeSerializeFMUstate", "serializedState", serializedState) ||
        nullPointer(S, "fmi2DeSerializeFMUstate", "FMUstate", FMUstate))
        return fmi2Error;
    if (size != sizeof(SerializedState)) {
        logMessage(S, fmi2Error, "logStatusError", "fmi2DeSerializeFMUstate: wrong size %lu.",
                   (unsigned long)size);
        return fmi2Error;
    }
    memcpy(&s, serializedState, sizeof(s));
    if (memcmp(s.magic, STATE_MAGIC, sizeof(s.magic)) != 0 || s.nAxes != N_AXES ||
        s.size != sizeof(SerializedState)) {
        logMessage(S, fmi2Error, "logStatusError",
                   "fmi2DeSerializeFMUstate: not a state of this model.");
        return fmi2Error;
    }
    copy = (ModelData *)*FMUstate;
    if (!copy) {
        copy = (ModelData *)S->cb.allocateMemory(1, sizeof(ModelData));
        if (!copy) return fmi2Error;
    }
    memcpy(copy, &s.m, sizeof(ModelData));
    *FMUstate = copy;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    Instance *S = (Instance *)c;
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    logMessage(S, fmi2Error, "logStatusError",
               "fmi2GetDirectionalDerivative: not provided (providesDirectionalDerivative=false).");
    return fmi2Error;
}

/* ------------------------------------------------------------------------------------------ */
/* Co-Simulation                                                                              */
/* ------------------------------------------------------------------------------------------ */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    Instance *S = (Instance *)c;
    (void)vr;
    (void)order;
    (void)value;
    if (!S) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    logMessage(S, fmi2Error, "logStatusError",
               "fmi2SetRealInputDerivatives: inputs are held constant (canInterpolateInputs=false).");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    Instance *S = (Instance *)c;
    (void)vr;
    (void)order;
    (void)value;
    if (!S) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    logMessage(S, fmi2Error, "logStatusError",
               "fmi2GetRealOutputDerivatives: maxOutputDerivativeOrder=0.");
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Instance *S = (Instance *)c;
    const double t = currentCommunicationPoint, h = communicationStepSize;
    double ratio, hs, tolerance;
    long n, step;
    int i, j;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (invalidState(S, "fmi2DoStep", MASK_fmi2DoStep)) return fmi2Error;
    if (!isfinite(t) || !isfinite(h) || h < 0.0) {
        logMessage(S, fmi2Error, "logStatusError",
                   "fmi2DoStep: invalid communication point %.17g or step size %.17g.", t, h);
        return fmi2Error;
    }
    /* the communication point must be where the last step ended (up to rounding of the
     * caller's time arithmetic); the FMU keeps no running float sum of its own */
    tolerance = 1e-9 * (fabs(t) > 1.0 ? fabs(t) : 1.0);
    if (fabs(t - S->m.time) > tolerance) {
        logMessage(S, fmi2Error, "logStatusError",
                   "fmi2DoStep: communication point %.17g does not match the FMU time %.17g.", t,
                   S->m.time);
        return fmi2Error;
    }
    if (h == 0.0) {
        S->m.nSubSteps = 0;
        return fmi2OK;
    }
    /* n = ceil(h / H_MAX) equal sub-steps; the tiny margin keeps h = m * H_MAX (as computed
     * in floating point) at m sub-steps instead of m + 1 */
    ratio = h / H_MAX;
    if (ratio > MAX_SUB_STEPS) {
        logMessage(S, fmi2Error, "logStatusError",
                   "fmi2DoStep: step size %.17g s is too large (more than %.0f sub-steps).", h,
                   MAX_SUB_STEPS);
        return fmi2Error;
    }
    n = (long)ceil(ratio * (1.0 - 1e-12));
    if (n < 1) n = 1;
    hs = h / (double)n;
    for (i = 0; i < N_AXES; i++) {
        Axis *a = &S->m.axis[i];
        for (step = 0; step < n; step++) rk4Step(a, hs);
        for (j = 0; j < 4; j++) {
            if (!isfinite(a->x[j])) {
                logMessage(S, fmi2Error, "logStatusError",
                           "fmi2DoStep: the state of axis %d is no longer finite at t = %.17g.",
                           i, t + h);
                S->m.modelState = Error;
                return fmi2Error;
            }
        }
    }
    S->m.nSubSteps = (int)n;
    S->m.time = t + h;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    Instance *S = (Instance *)c;
    logMessage(S, fmi2Error, "logStatusError",
               "fmi2CancelStep: steps are never asynchronous (canRunAsynchronuously=false).");
    return fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    Instance *S = (Instance *)c;
    (void)s;
    (void)value;
    if (invalidState(S, "fmi2GetStatus", MASK_fmi2GetStatus)) return fmi2Error;
    return fmi2Discard; /* fmi2DoStep never returns fmi2Pending */
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    Instance *S = (Instance *)c;
    if (invalidState(S, "fmi2GetRealStatus", MASK_fmi2GetStatus)) return fmi2Error;
    if (nullPointer(S, "fmi2GetRealStatus", "value", value)) return fmi2Error;
    if (s == fmi2LastSuccessfulTime) {
        *value = S->m.time;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    Instance *S = (Instance *)c;
    (void)s;
    (void)value;
    if (invalidState(S, "fmi2GetIntegerStatus", MASK_fmi2GetStatus)) return fmi2Error;
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    Instance *S = (Instance *)c;
    if (invalidState(S, "fmi2GetBooleanStatus", MASK_fmi2GetStatus)) return fmi2Error;
    if (nullPointer(S, "fmi2GetBooleanStatus", "value", value)) return fmi2Error;
    if (s == fmi2Terminated) {
        *value = fmi2False; /* the model never asks to terminate */
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    Instance *S = (Instance *)c;
    (void)s;
    (void)value;
    if (invalidState(S, "fmi2GetStringStatus", MASK_fmi2GetStatus)) return fmi2Error;
    return fmi2Discard;
}
