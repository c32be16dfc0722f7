/* X-Y table plant (docs/physics.md §4), with the drive firmware of both motors.
 *
 * Two independent ballscrew feed-drive axes, X and Y, each the two-inertia torsional model of
 * the ballscrew plant (fmus/common/two_inertia_axis.h) with a constant stiffness k_t:
 *   J_m th_m'' = T_m - c(w_m - w_L) - k_t(th_m - th_L) - B_m w_m - T_c_m tanh(w_m/w_s)
 *   J_L th_L'' = c(w_m - w_L) + k_t(th_m - th_L) + r_g F_load
 *                - (b_L r_g^2 w_L + F_c r_g tanh(w_L/w_s))
 * with r_g = h_p/(2 pi) and the table at x = r_g th_L, read by a linear scale quantised to
 * scale_resolution. The table's Coulomb friction F_c gives the torque steps at a velocity
 * reversal (the quadrant spikes of a circular test). The axes share no state: nothing
 * couples them but the bus. States x = [th_mx, w_mx, th_Lx, w_Lx, th_my, w_my, th_Ly, w_Ly].
 *
 * Firmware: one DriveFirmwareState per motor (fmus/common/drive_firmware.c), prefixes fwx_
 * and fwy_; the velocity unit of each is its table's m/s. */
#include <math.h>
#include <stdio.h>

#include "drive_firmware.h"
#include "model.h"
#include "two_inertia_axis.h"

#define TWO_PI 6.283185307179586
#define RK4_STABLE 2.5 /* |h lambda| kept below the RK4 limits (2.785 real, 2.83 imaginary) */
#define N_AXES 2
#define N_AXIS_STATES 4 /* axis i has the states x[4 i .. 4 i + 3] */

typedef struct {
    DriveFirmwareState fw;
    double torque_Nm; /* motor torque held over the current tick (ZOH) */
} AxisData;

typedef struct {
    AxisData axis[N_AXES];
} XYTableData;

const ModelInfo MODEL_INFO = {N_AXES * N_AXIS_STATES, sizeof(XYTableData)};

/* The mechanics of the axis whose variables end in _s. */
#define AXIS_MECHANICS(v, s)                                                              \
    ((TwoInertiaAxis){(v)->J_m_##s, (v)->J_L_##s, (v)->k_t_##s, (v)->c_##s,              \
                      (v)->h_p_##s / TWO_PI, (v)->B_m_##s, (v)->T_c_m_##s, (v)->b_L_##s, \
                      (v)->F_c_##s, (v)->w_s})

/* The firmware command of one bus cycle from the inputs of firmware prefix p. */
#define AXIS_COMMAND(v, p)                                                                \
    ((DriveFirmwareCommand){(v)->p##mode, (v)->p##position_target, (v)->p##velocity_target, \
                            (v)->p##torque_target, (v)->p##velocity_offset,               \
                            (v)->p##torque_offset, (v)->p##exc_point, (v)->p##exc,        \
                            N_##p##exc})

/* One axis's variables: its inputs, firmware settings and the outputs it writes. */
typedef struct {
    const char *label;     /* "X" */
    const char *fw_prefix; /* "fwx_" */
    const char *suffix;    /* "_x", for messages */
    fmi2Boolean fw_enable;
    double T_m, F_load;
    DriveFirmwareGains gains;
    DriveFirmwareCommand cmd;
    double *theta_m, *omega_m, *x_table, *v_table, *a_table, *x_scale, *torque;
    double *tr_torque, *tr_omega_m, *tr_v_table, *tr_a_table;
    int n_trace;
    fmi2Boolean *torque_limited;
} AxisVariables;

#define AXIS_VARIABLES(v, s, p, LABEL)                                                    \
    ((AxisVariables){LABEL, #p, "_" #s, (v)->p##enable, (v)->T_m_##s, (v)->F_load_##s,    \
                     DRIVE_FIRMWARE_GAINS(v, p), AXIS_COMMAND(v, p), &(v)->theta_m_##s,   \
                     &(v)->omega_m_##s, &(v)->x_table_##s, &(v)->v_table_##s,             \
                     &(v)->a_table_##s, &(v)->x_scale_##s, &(v)->torque_##s,              \
                     (v)->tr_torque_##s, (v)->tr_omega_m_##s, (v)->tr_v_table_##s,        \
                     (v)->tr_a_table_##s, N_tr_torque_##s, &(v)->p##torque_limited})

static TwoInertiaAxis mechanics(const ModelVariables *v, int i) {
    return i == 0 ? AXIS_MECHANICS(v, x) : AXIS_MECHANICS(v, y);
}

static AxisVariables axis_variables(ModelVariables *v, int i) {
    return i == 0 ? AXIS_VARIABLES(v, x, fwx_, "X") : AXIS_VARIABLES(v, y, fwy_, "Y");
}

void model_set_defaults(ModelInstance *m) {
    XYTableData *d = (XYTableData *)m->data;
    int i;
    for (i = 0; i < N_AXES; i++) drive_firmware_reset(&d->axis[i].fw);
}

#define REQUIRE(cond, name, suffix, value, rule)                                          \
    if (!(cond)) {                                                                         \
        model_log_error(m, "%s%s = %g %s", name, suffix, (double)(value), rule);           \
        return false;                                                                      \
    }

static bool check_axis(ModelInstance *m, int i) {
    const ModelVariables *v = &m->v;
    const AxisVariables a = axis_variables(&m->v, i);
    const TwoInertiaAxis p = mechanics(v, i);
    const char *s = a.suffix;
    const double h = v->tick / (double)m->n_substeps;
    static const char *const rate[] = {"motor friction (B_m, T_c_m over w_s)",
                                       "table friction (b_L, F_c over w_s)",
                                       "torsional mode sqrt(k_t (1/J_m + 1/J_L))"};
    char msg[256];
    double hl;
    int what;
    REQUIRE(p.J_m > 0.0, "J_m", s, p.J_m, "must be > 0");
    REQUIRE(p.J_L > 0.0, "J_L", s, p.J_L, "must be > 0");
    REQUIRE(p.k > 0.0, "k_t", s, p.k, "must be > 0");
    REQUIRE(p.c >= 0.0, "c", s, p.c, "must be >= 0");
    REQUIRE(p.r_g > 0.0, "h_p", s, p.r_g * TWO_PI, "must be > 0");
    REQUIRE(p.B_m >= 0.0, "B_m", s, p.B_m, "must be >= 0");
    REQUIRE(p.T_c_m >= 0.0, "T_c_m", s, p.T_c_m, "must be >= 0");
    REQUIRE(p.b_L >= 0.0, "b_L", s, p.b_L, "must be >= 0");
    REQUIRE(p.F_c_L >= 0.0, "F_c", s, p.F_c_L, "must be >= 0");
    if (!drive_firmware_check_gains(&a.gains, a.fw_prefix, msg, sizeof(msg))) {
        model_log_error(m, "%s", msg);
        return false;
    }
    /* Fixed-step RK4 diverges beyond |h lambda| ~ 2.8: refuse such parameters. */
    hl = two_inertia_rk4_hlambda(&p, h, &what);
    if (hl > RK4_STABLE) {
        model_log_error(m, "%s axis: the %s is too fast for an RK4 sub-step of %g s (h lambda "
                        "= %.3g > %g): raise w_s or lower max_substep", a.label, rate[what], h,
                        hl, RK4_STABLE);
        return false;
    }
    return true;
}

bool model_check_parameters(ModelInstance *m) {
    const ModelVariables *v = &m->v;
    int i;
    REQUIRE(v->w_s > 0.0, "w_s", "", v->w_s, "must be > 0");
    REQUIRE(v->scale_resolution > 0.0, "scale_resolution", "", v->scale_resolution,
            "must be > 0");
    for (i = 0; i < N_AXES; i++) {
        if (!check_axis(m, i)) return false;
    }
    return true;
}

void model_derivatives(const ModelInstance *m, const double *x, double *dx) {
    const XYTableData *d = (const XYTableData *)m->data;
    const TwoInertiaAxis ax = mechanics(&m->v, 0), ay = mechanics(&m->v, 1);
    two_inertia_derivatives(&ax, d->axis[0].torque_Nm, m->v.F_load_x, x, dx);
    two_inertia_derivatives(&ay, d->axis[1].torque_Nm, m->v.F_load_y, x + N_AXIS_STATES,
                            dx + N_AXIS_STATES);
}

static void update_outputs(ModelInstance *m) {
    const XYTableData *d = (const XYTableData *)m->data;
    double dx[N_AXES * N_AXIS_STATES];
    int i;
    model_derivatives(m, m->x, dx);
    for (i = 0; i < N_AXES; i++) {
        const AxisVariables a = axis_variables(&m->v, i);
        const double r_g = mechanics(&m->v, i).r_g;
        const double *x = m->x + N_AXIS_STATES * i;
        *a.theta_m = x[0];
        *a.omega_m = x[1];
        *a.x_table = r_g * x[2];
        *a.v_table = r_g * x[3];
        *a.a_table = r_g * dx[N_AXIS_STATES * i + 3];
        *a.x_scale = floor(*a.x_table / m->v.scale_resolution) * m->v.scale_resolution;
        *a.torque = d->axis[i].torque_Nm;
    }
}

static void clear_traces(ModelVariables *v, int from) {
    int i, j;
    for (i = 0; i < N_AXES; i++) {
        const AxisVariables a = axis_variables(v, i);
        for (j = from; j < a.n_trace; j++) {
            a.tr_torque[j] = a.tr_omega_m[j] = a.tr_v_table[j] = a.tr_a_table[j] = 0.0;
        }
    }
}

void model_initialize(ModelInstance *m) {
    XYTableData *d = (XYTableData *)m->data;
    int i;
    for (i = 0; i < MODEL_INFO.n_states; i++) m->x[i] = 0.0;
    for (i = 0; i < N_AXES; i++) {
        const AxisVariables a = axis_variables(&m->v, i);
        drive_firmware_reset(&d->axis[i].fw);
        d->axis[i].torque_Nm = a.fw_enable ? 0.0 : a.T_m;
        *a.torque_limited = fmi2False;
    }
    clear_traces(&m->v, 0);
    update_outputs(m);
}

bool model_tick(ModelInstance *m, int k, int n_ticks) {
    XYTableData *d = (XYTableData *)m->data;
    int i;
    for (i = 0; i < N_AXES; i++) {
        const AxisVariables a = axis_variables(&m->v, i);
        AxisData *ad = &d->axis[i];
        if (!a.fw_enable) {
            ad->torque_Nm = a.T_m;
            continue;
        }
        if (k == 0) {
            char msg[256];
            if (!drive_firmware_check_command(&a.cmd, a.fw_prefix, msg, sizeof(msg))) {
                model_log_error(m, "%s", msg);
                return false;
            }
            *a.torque_limited = fmi2False;
        }
        /* the table acceleration (firmware velocity unit m/s per s) at the tick start, from
         * the derivatives with the torque of the previous tick (update_outputs at its end) */
        ad->torque_Nm = drive_firmware_tick(&ad->fw, &a.gains, &a.cmd,
                                            m->x[N_AXIS_STATES * i], *a.a_table, m->tick_s, k,
                                            n_ticks);
        if (ad->fw.limited) *a.torque_limited = fmi2True;
    }
    return true;
}

bool model_outputs(ModelInstance *m, int k, int n_ticks) {
    int i;
    update_outputs(m);
    for (i = 0; i < N_AXES; i++) {
        const AxisVariables a = axis_variables(&m->v, i);
        if (k >= 0 && k < a.n_trace) {
            a.tr_torque[k] = *a.torque;
            a.tr_omega_m[k] = *a.omega_m;
            a.tr_v_table[k] = *a.v_table;
            a.tr_a_table[k] = *a.a_table;
        }
    }
    if (k == n_ticks - 1) clear_traces(&m->v, n_ticks);
    return true;
}
