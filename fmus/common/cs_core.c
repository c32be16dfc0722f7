/* The co-simulation core shared by fmi2_glue.c and fmi3_glue.c (see cs_core.h): instance
 * bookkeeping, the integer tick clock, the doStep loop with the fixed-step classic RK4
 * integrator, value-reference lookups and the get/set loops. Both FMI versions run exactly
 * these operations, so an FMU of either version steps bit for bit like the other. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cs_core.h"

/* Largest |time| in s that converts to int64 ns without overflow, with margin. */
#define MAX_TIME_S 9.0e9

/* ------------------------------------------------------------------ logging */

void model_log_error(const ModelInstance *m, const char *format, ...) {
    va_list args;
    if (m == NULL) return;
    va_start(args, format);
    glue_log(m, true, "logStatusError", format, args);
    va_end(args);
}

void model_log_info(const ModelInstance *m, const char *format, ...) {
    va_list args;
    if (m == NULL || !m->logging_on || !m->log_all) return;
    va_start(args, format);
    glue_log(m, false, "logAll", format, args);
    va_end(args);
}

bool cs_fail(ModelInstance *m, const char *format, ...) {
    va_list args;
    va_start(args, format);
    glue_log(m, true, "logStatusError", format, args);
    va_end(args);
    m->state = STATE_ERROR;
    return false;
}

bool cs_check_state(ModelInstance *m, const char *f, int mask) {
    if (m == NULL) return false;
    if (!(m->state & mask)) {
        return cs_fail(m, "%s must not be called in state '%s'", f, glue_state_name(m->state));
    }
    return true;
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

ModelInstance *cs_instantiate(const ModelInstance *proto, size_t size, const char *f,
                              bool logging_on) {
    ModelInstance *m;
    if (MODEL_INFO.n_states > MODEL_MAX_STATES) {
        model_log_error(proto, "%s: model has %d states, glue supports %d", f,
                        MODEL_INFO.n_states, MODEL_MAX_STATES);
        return NULL;
    }
    m = (ModelInstance *)calloc(1, size);
    if (m == NULL) {
        model_log_error(proto, "%s: out of memory", f);
        return NULL;
    }
    memcpy(m, proto, size); /* the glue's part: its logger and environment */
    m->instance_name = (char *)malloc(strlen(proto->instance_name) + 1);
    m->data = MODEL_INFO.data_size ? calloc(1, MODEL_INFO.data_size) : NULL;
    if (m->instance_name == NULL || (MODEL_INFO.data_size && m->data == NULL)) {
        model_log_error(proto, "%s: out of memory", f);
        free(m->instance_name);
        free(m->data);
        free(m);
        return NULL;
    }
    strcpy(m->instance_name, proto->instance_name);
    m->logging_on = logging_on;
    m->log_all = true;
    m->state = STATE_INSTANTIATED;
    apply_defaults(m);
    model_log_info(m, "%s: %s instantiated", f, MODEL_IDENTIFIER_STRING);
    return m;
}

void cs_free_instance(ModelInstance *m) {
    if (m == NULL) return;
    /* Free in every state the standard allows freeing in, and anyway: never leak. */
    free(m->data);
    free(m->instance_name);
    free(m);
}

bool cs_set_debug_logging(ModelInstance *m, const char *f, bool logging_on, size_t n_categories,
                          const char *const categories[]) {
    size_t i;
    bool all = false;
    for (i = 0; i < n_categories; i++) {
        if (categories == NULL || categories[i] == NULL) {
            return cs_fail(m, "%s: category %u is NULL", f, (unsigned)i);
        }
        if (strcmp(categories[i], "logAll") == 0) {
            all = true;
        } else if (strcmp(categories[i], "logStatusError") != 0) {
            return cs_fail(m, "%s: unknown log category '%s'", f, categories[i]);
        }
    }
    m->logging_on = logging_on;
    /* no categories means all categories */
    m->log_all = n_categories == 0 ? true : all;
    return true;
}

bool cs_set_start_time(ModelInstance *m, const char *f, double start_time) {
    if (!isfinite(start_time) || fabs(start_time) > MAX_TIME_S) {
        return cs_fail(m, "%s: startTime = %g s is not a finite time", f, start_time);
    }
    m->start_ns = llround(start_time * 1e9);
    return true;
}

/* The glue's own parameters: the tick must be a whole, positive number of ns. */
static bool setup_clock(ModelInstance *m) {
    const double tick = m->v.tick;
    const double max_substep = m->v.max_substep;
    double ratio;
    if (!(tick > 0.0) || tick > 1.0) {
        return cs_fail(m, "tick = %g s must be in (0, 1] s", tick);
    }
    m->tick_ns = llround(tick * 1e9);
    if (m->tick_ns <= 0 || fabs(tick * 1e9 - (double)m->tick_ns) > 1e-6) {
        return cs_fail(m, "tick = %.17g s must be a whole number of ns", tick);
    }
    if (!(max_substep > 0.0)) {
        return cs_fail(m, "max_substep = %g s must be > 0", max_substep);
    }
    /* n = ceil(tick / max_substep); the tiny tolerance keeps 125 us / 31.25 us at 4. */
    ratio = tick / max_substep;
    if (ratio > 100000.0) {
        return cs_fail(m, "max_substep = %g s gives %g sub-steps per tick (max 100000)",
                       max_substep, ceil(ratio));
    }
    m->n_substeps = (int)ceil(ratio * (1.0 - 1e-12));
    if (m->n_substeps < 1) m->n_substeps = 1;
    m->tick_s = tick;
    if (m->start_ns % m->tick_ns != 0) {
        return cs_fail(m, "start time %lld ns is not a whole number of ticks (%lld ns)",
                       (long long)m->start_ns, (long long)m->tick_ns);
    }
    m->tick_count = m->start_ns / m->tick_ns;
    return true;
}

bool cs_exit_initialization_mode(ModelInstance *m, const char *f) {
    if (!setup_clock(m)) return false;
    if (!model_check_parameters(m)) {
        m->state = STATE_ERROR;
        return false;
    }
    model_initialize(m);
    m->state = STATE_STEP_COMPLETE;
    model_log_info(m, "%s: %d RK4 sub-steps per %lld ns tick", f, m->n_substeps,
                   (long long)m->tick_ns);
    return true;
}

void cs_reset(ModelInstance *m) {
    m->state = STATE_INSTANTIATED;
    apply_defaults(m);
}

/* ------------------------------------------------------------------ values */

const VariableInfo *cs_variable(fmi2ValueReference vr) {
    int index;
    if (vr > (fmi2ValueReference)MODEL_MAX_VR || (index = MODEL_VR_INDEX[vr]) < 0) return NULL;
    return &MODEL_VARIABLE_INFO[index];
}

/* The model variable of vr if it is one of `type`; else refused through the glue. */
static const VariableInfo *lookup(ModelInstance *m, const char *f, fmi2ValueReference vr,
                                  VariableType type, bool set) {
    const VariableInfo *info = cs_variable(vr);
    if (info == NULL || info->type != type) {
        glue_refuse_reference(m, f, vr, type, set);
        return NULL;
    }
    return info;
}

static void *address(ModelInstance *m, const VariableInfo *info) {
    return (char *)&m->v + info->offset;
}

bool cs_get_values(ModelInstance *m, const char *f, const fmi2ValueReference vr[], size_t nvr,
                   void *values, VariableType type) {
    size_t i;
    if (nvr > 0 && (vr == NULL || values == NULL)) return cs_fail(m, "%s: NULL argument", f);
    /* In initialization mode the outputs follow the parameters set so far. */
    if (m->state == STATE_INITIALIZATION_MODE) model_initialize(m);
    for (i = 0; i < nvr; i++) {
        const VariableInfo *info;
        if (type == VAR_REAL && glue_get_own_real(m, vr[i], &((fmi2Real *)values)[i])) continue;
        info = lookup(m, f, vr[i], type, false);
        if (info == NULL) return false;
        switch (type) {
            case VAR_REAL: ((fmi2Real *)values)[i] = *(fmi2Real *)address(m, info); break;
            case VAR_INTEGER:
                ((fmi2Integer *)values)[i] = *(fmi2Integer *)address(m, info);
                break;
            case VAR_BOOLEAN: glue_put_boolean(values, i, *(fmi2Boolean *)address(m, info)); break;
        }
    }
    return true;
}

/* May variable `info` be set in the current state? Inputs and parameters before
 * initialization, inputs and tunable parameters after it. */
static bool settable(ModelInstance *m, const char *f, const VariableInfo *info) {
    if (info->causality == CAUSALITY_OUTPUT || info->causality == CAUSALITY_LOCAL) {
        return cs_fail(m, "%s: %s is an output and cannot be set", f, info->name);
    }
    if (m->state == STATE_STEP_COMPLETE && info->causality == CAUSALITY_PARAMETER &&
        info->variability == VARIABILITY_FIXED) {
        return cs_fail(m, "%s: %s is a fixed parameter and cannot be set after initialization",
                       f, info->name);
    }
    return true;
}

bool cs_set_values(ModelInstance *m, const char *f, const fmi2ValueReference vr[], size_t nvr,
                   const void *values, VariableType type) {
    size_t i;
    bool tunable_changed = false;
    if (nvr > 0 && (vr == NULL || values == NULL)) return cs_fail(m, "%s: NULL argument", f);
    for (i = 0; i < nvr; i++) {
        const VariableInfo *info = lookup(m, f, vr[i], type, true);
        if (info == NULL || !settable(m, f, info)) return false;
        if (type == VAR_REAL && !isfinite(((const fmi2Real *)values)[i])) {
            return cs_fail(m, "%s: %s = %g is not finite", f, info->name,
                           ((const fmi2Real *)values)[i]);
        }
    }
    for (i = 0; i < nvr; i++) {
        const VariableInfo *info = cs_variable(vr[i]);
        switch (type) {
            case VAR_REAL: *(fmi2Real *)address(m, info) = ((const fmi2Real *)values)[i]; break;
            case VAR_INTEGER:
                *(fmi2Integer *)address(m, info) = ((const fmi2Integer *)values)[i];
                break;
            case VAR_BOOLEAN:
                *(fmi2Boolean *)address(m, info) = glue_take_boolean(values, i);
                break;
        }
        if (info->causality == CAUSALITY_PARAMETER) tunable_changed = true;
    }
    if (tunable_changed && m->state == STATE_STEP_COMPLETE && !model_check_parameters(m)) {
        m->state = STATE_ERROR;
        return false;
    }
    return true;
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

bool cs_do_step(ModelInstance *m, const char *f, double current_time, double step_size) {
    int64_t t_ns, h_ns, now_ns, n_ticks;
    int k, j, i;
    double h;
    if (!isfinite(current_time) || fabs(current_time) > MAX_TIME_S) {
        return cs_fail(m, "%s: currentCommunicationPoint = %g s is not a finite time", f,
                       current_time);
    }
    if (!isfinite(step_size) || !(step_size > 0.0) || step_size > MAX_TIME_S) {
        return cs_fail(m, "%s: communicationStepSize = %g s must be finite and > 0", f,
                       step_size);
    }
    /* Integer time (docs/architecture.md "Time"): compare in whole ns, never as float sums. */
    t_ns = llround(current_time * 1e9);
    h_ns = llround(step_size * 1e9);
    now_ns = m->tick_count * m->tick_ns;
    if (t_ns != now_ns) {
        return cs_fail(m, "%s: currentCommunicationPoint = %.12g s (%lld ns) is not the FMU's "
                          "current time %.12g s (%lld ns)",
                       f, current_time, (long long)t_ns, (double)now_ns * 1e-9,
                       (long long)now_ns);
    }
    if (h_ns % m->tick_ns != 0) {
        return cs_fail(m, "%s: communicationStepSize = %.12g s (%lld ns) is not a whole number "
                          "of ticks (tick = %lld ns)",
                       f, step_size, (long long)h_ns, (long long)m->tick_ns);
    }
    n_ticks = h_ns / m->tick_ns;
    if (n_ticks > 1000000000LL) {
        return cs_fail(m, "%s: %lld ticks in one step is too many", f, (long long)n_ticks);
    }
    h = m->tick_s / (double)m->n_substeps;
    for (k = 0; k < (int)n_ticks; k++) {
        if (!model_tick(m, k, (int)n_ticks)) {
            m->state = STATE_ERROR;
            return false;
        }
        for (j = 0; j < m->n_substeps; j++) rk4_step(m, m->x, h);
        m->tick_count++;
        for (i = 0; i < MODEL_INFO.n_states; i++) {
            if (!isfinite(m->x[i])) {
                return cs_fail(m, "%s: state %d diverged (%g) at t = %.9f s; check the "
                                  "parameters and max_substep",
                               f, i, m->x[i], (double)(m->tick_count * m->tick_ns) * 1e-9);
            }
        }
        if (!model_outputs(m, k, (int)n_ticks)) {
            m->state = STATE_ERROR;
            return false;
        }
    }
    return true;
}
