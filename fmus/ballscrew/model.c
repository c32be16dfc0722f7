/* Ballscrew feed drive plant (docs/physics.md §1, textbook §6.6), with the drive firmware.
 *
 * Two-inertia torsional model, damping c between the inertias (text eqs. 6.88-6.93; the
 * equations are fmus/common/two_inertia_axis.h, shared with the X-Y table):
 *   J_m th_m'' = T_m - c(w_m - w_L) - k(th_m - th_L) - B_m w_m - T_c_m tanh(w_m/w_s)
 *   J_L th_L'' = c(w_m - w_L) + k(th_m - th_L) + r_g F_load
 *                - (b_L r_g^2 w_L + F_c_L r_g tanh(w_L/w_s))
 * with r_g = h_p/(2 pi), table x = r_g th_L. States x = [th_m, w_m, th_L, w_L].
 *
 * Stiffness k: k_t (stiffness_model 0), or position dependent (stiffness_model 1, text
 * Fig. 6.14 discussion and DIN 69051-6): the screw between a bearing and the nut is a
 * segment of length l with stiffness k_screw L_screw / l; each bearing is in series with
 * its segment; the two paths act in parallel when the right bearing is preloaded (else
 * the left path alone); nut and coupling are in series with the result. */
#include <math.h>
#include <stdio.h>

#include "drive_firmware.h"
#include "model.h"
#include "two_inertia_axis.h"

#define TWO_PI 6.283185307179586
#define MIN_SEGMENT_M 1e-3   /* screw segments shorter than this are clamped (no k -> inf) */
#define RK4_STABLE 2.5       /* |h lambda| kept below the RK4 real-axis limit 2.785 */

typedef struct {
    DriveFirmwareState fw;
    double torque_Nm; /* motor torque held over the current tick (ZOH) */
} BallscrewData;

const ModelInfo MODEL_INFO = {4, sizeof(BallscrewData)};

static double series2(double a, double b) { return 1.0 / (1.0 / a + 1.0 / b); }

/* Effective torsional stiffness (N m/rad) at table position x_table_m. */
static double stiffness(const ModelVariables *v, double x_table_m) {
    double x_nut, l_left, l_right, left, right, paths;
    if (v->stiffness_model == 0) return v->k_t;
    x_nut = v->x_nut0 + x_table_m;
    l_left = fmax(x_nut, MIN_SEGMENT_M);
    l_right = fmax(v->L_screw - x_nut, MIN_SEGMENT_M);
    left = series2(v->k_bearing_left, v->k_screw * v->L_screw / l_left);
    right = series2(v->k_bearing_right, v->k_screw * v->L_screw / l_right);
    paths = v->bearing_right_preloaded ? left + right : left;
    return 1.0 / (1.0 / paths + 1.0 / v->k_nut + 1.0 / v->k_coupling);
}

static DriveFirmwareGains fw_gains(const ModelVariables *v) {
    return DRIVE_FIRMWARE_GAINS(v, fw_);
}

void model_set_defaults(ModelInstance *m) {
    BallscrewData *d = (BallscrewData *)m->data;
    drive_firmware_reset(&d->fw);
}

#define REQUIRE(cond, name, value, rule)                                                 \
    if (!(cond)) {                                                                       \
        model_log_error(m, "%s = %g %s", name, (double)(value), rule);                   \
        return false;                                                                    \
    }

bool model_check_parameters(ModelInstance *m) {
    const ModelVariables *v = &m->v;
    DriveFirmwareGains g = fw_gains(v);
    char msg[256];
    double r_g, h, lambda;
    REQUIRE(v->J_m > 0.0, "J_m", v->J_m, "must be > 0");
    REQUIRE(v->J_L > 0.0, "J_L", v->J_L, "must be > 0");
    REQUIRE(v->k_t > 0.0, "k_t", v->k_t, "must be > 0");
    REQUIRE(v->c >= 0.0, "c", v->c, "must be >= 0");
    REQUIRE(v->h_p > 0.0, "h_p", v->h_p, "must be > 0");
    REQUIRE(v->stiffness_model == 0 || v->stiffness_model == 1, "stiffness_model",
            v->stiffness_model, "must be 0 (constant) or 1 (position dependent)");
    REQUIRE(v->k_bearing_left > 0.0, "k_bearing_left", v->k_bearing_left, "must be > 0");
    REQUIRE(v->k_bearing_right > 0.0, "k_bearing_right", v->k_bearing_right, "must be > 0");
    REQUIRE(v->k_screw > 0.0, "k_screw", v->k_screw, "must be > 0");
    REQUIRE(v->L_screw > 0.0, "L_screw", v->L_screw, "must be > 0");
    REQUIRE(v->k_nut > 0.0, "k_nut", v->k_nut, "must be > 0");
    REQUIRE(v->k_coupling > 0.0, "k_coupling", v->k_coupling, "must be > 0");
    REQUIRE(v->x_nut0 > 0.0 && v->x_nut0 < v->L_screw, "x_nut0", v->x_nut0,
            "must lie inside the screw (0, L_screw)");
    REQUIRE(v->B_m >= 0.0, "B_m", v->B_m, "must be >= 0");
    REQUIRE(v->T_c_m >= 0.0, "T_c_m", v->T_c_m, "must be >= 0");
    REQUIRE(v->b_L >= 0.0, "b_L", v->b_L, "must be >= 0");
    REQUIRE(v->F_c_L >= 0.0, "F_c_L", v->F_c_L, "must be >= 0");
    REQUIRE(v->w_s > 0.0, "w_s", v->w_s, "must be > 0");
    REQUIRE(v->scale_resolution > 0.0, "scale_resolution", v->scale_resolution, "must be > 0");
    if (!drive_firmware_check_gains(&g, "fw_", msg, sizeof(msg))) {
        model_log_error(m, "%s", msg);
        return false;
    }
    /* Fixed-step RK4 is stable for real eigenvalues |h lambda| < 2.785 and for the
     * oscillatory mode |h omega| < 2.8: refuse parameters that would diverge. The
     * tanh friction acts as a viscous term T_c/w_s near zero velocity. */
    r_g = v->h_p / TWO_PI;
    h = v->tick / (double)m->n_substeps;
    lambda = (v->B_m + v->T_c_m / v->w_s) / v->J_m;
    if (h * lambda > RK4_STABLE) {
        model_log_error(m, "T_c_m = %g N.m with w_s = %g rad/s (and B_m = %g) is too stiff "
                        "for an RK4 sub-step of %g s (h lambda = %.3g > %g): raise w_s or "
                        "lower max_substep", v->T_c_m, v->w_s, v->B_m, h, h * lambda,
                        RK4_STABLE);
        return false;
    }
    lambda = (v->b_L * r_g * r_g + v->F_c_L * r_g / v->w_s) / v->J_L;
    if (h * lambda > RK4_STABLE) {
        model_log_error(m, "F_c_L = %g N with w_s = %g rad/s (and b_L = %g) is too stiff "
                        "for an RK4 sub-step of %g s (h lambda = %.3g > %g): raise w_s or "
                        "lower max_substep", v->F_c_L, v->w_s, v->b_L, h, h * lambda,
                        RK4_STABLE);
        return false;
    }
    lambda = sqrt(stiffness(v, 0.0) * (1.0 / v->J_m + 1.0 / v->J_L));
    if (h * lambda > RK4_STABLE) {
        model_log_error(m, "stiffness %g N.m/rad gives omega = %g rad/s, too fast for an RK4 "
                        "sub-step of %g s: lower max_substep", stiffness(v, 0.0), lambda, h);
        return false;
    }
    return true;
}

/* The axis at state x: the shared two-inertia model with the stiffness at the table. */
static TwoInertiaAxis axis(const ModelVariables *v, const double *x) {
    TwoInertiaAxis a;
    a.J_m = v->J_m;
    a.J_L = v->J_L;
    a.r_g = v->h_p / TWO_PI;
    a.k = stiffness(v, a.r_g * x[2]);
    a.c = v->c;
    a.B_m = v->B_m;
    a.T_c_m = v->T_c_m;
    a.b_L = v->b_L;
    a.F_c_L = v->F_c_L;
    a.w_s = v->w_s;
    return a;
}

void model_derivatives(const ModelInstance *m, const double *x, double *dx) {
    const BallscrewData *d = (const BallscrewData *)m->data;
    const TwoInertiaAxis a = axis(&m->v, x);
    two_inertia_derivatives(&a, d->torque_Nm, m->v.F_load, x, dx);
}

static void update_outputs(ModelInstance *m) {
    ModelVariables *v = &m->v;
    const BallscrewData *d = (const BallscrewData *)m->data;
    const double r_g = v->h_p / TWO_PI;
    double dx[4];
    model_derivatives(m, m->x, dx);
    v->theta_m = m->x[0];
    v->omega_m = m->x[1];
    v->x_table = r_g * m->x[2];
    v->v_table = r_g * m->x[3];
    v->a_table = r_g * dx[3];
    v->x_scale = floor(v->x_table / v->scale_resolution) * v->scale_resolution;
    v->torque = d->torque_Nm;
    v->k_eff = stiffness(v, v->x_table);
}

void model_initialize(ModelInstance *m) {
    BallscrewData *d = (BallscrewData *)m->data;
    int j;
    for (j = 0; j < MODEL_INFO.n_states; j++) m->x[j] = 0.0;
    drive_firmware_reset(&d->fw);
    d->torque_Nm = m->v.fw_enable ? 0.0 : m->v.T_m;
    m->v.fw_torque_limited = fmi2False;
    for (j = 0; j < N_tr_torque; j++) {
        m->v.tr_torque[j] = m->v.tr_omega_m[j] = m->v.tr_v_table[j] = m->v.tr_a_table[j] = 0.0;
    }
    update_outputs(m);
}

bool model_tick(ModelInstance *m, int k, int n_ticks) {
    ModelVariables *v = &m->v;
    BallscrewData *d = (BallscrewData *)m->data;
    if (!v->fw_enable) {
        d->torque_Nm = v->T_m;
        return true;
    }
    {
        const DriveFirmwareGains g = fw_gains(v);
        DriveFirmwareCommand cmd;
        cmd.mode = v->fw_mode;
        cmd.position_target = v->fw_position_target;
        cmd.velocity_target = v->fw_velocity_target;
        cmd.torque_target_Nm = v->fw_torque_target;
        cmd.velocity_offset = v->fw_velocity_offset;
        cmd.torque_offset_Nm = v->fw_torque_offset;
        cmd.exc_point = v->fw_exc_point;
        cmd.exc = v->fw_exc;
        cmd.n_exc = N_fw_exc;
        if (k == 0) {
            char msg[256];
            if (!drive_firmware_check_command(&cmd, "fw_", msg, sizeof(msg))) {
                model_log_error(m, "%s", msg);
                return false;
            }
            v->fw_torque_limited = fmi2False;
        }
        /* a_table is the acceleration at the tick start, from the derivatives with the
         * torque of the previous tick (update_outputs at the end of that tick) */
        d->torque_Nm = drive_firmware_tick(&d->fw, &g, &cmd, m->x[0], v->a_table, m->tick_s, k,
                                           n_ticks);
        if (d->fw.limited) v->fw_torque_limited = fmi2True;
    }
    return true;
}

bool model_outputs(ModelInstance *m, int k, int n_ticks) {
    ModelVariables *v = &m->v;
    double x_nut;
    int j;
    update_outputs(m);
    if (k >= 0 && k < N_tr_torque) {
        v->tr_torque[k] = v->torque;
        v->tr_omega_m[k] = v->omega_m;
        v->tr_v_table[k] = v->v_table;
        v->tr_a_table[k] = v->a_table;
    }
    if (k == n_ticks - 1) {
        for (j = n_ticks; j < N_tr_torque; j++) {
            v->tr_torque[j] = v->tr_omega_m[j] = v->tr_v_table[j] = v->tr_a_table[j] = 0.0;
        }
    }
    x_nut = v->x_nut0 + v->x_table;
    if (!(x_nut > 0.0 && x_nut < v->L_screw)) {
        model_log_error(m, "x_nut = %g m (x_nut0 + x_table = %g + %g) ran off the screw "
                        "(0, L_screw = %g m)", x_nut, v->x_nut0, v->x_table, v->L_screw);
        return false;
    }
    return true;
}
