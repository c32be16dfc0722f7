/* Rack-and-pinion master-slave feed drive (docs/physics.md §2, "A plant that reproduces
 * Table 2"), with the drive firmware of both motors and the preload controller.
 *
 * Two motors drive one carriage through pinions on a rack. Mesh deflection of pinion i at
 * the rack is d_i = r th_i - x_c; with backlash (dead zone of width w_i, half h_i = w_i/2)
 *     F_i = k_i dz(d_i) + c_i d_i'   in contact (|d_i| > h_i, force never pulling), else 0
 *     dz(d) = d - sign(d) h_i,       c_i = 2 zeta_mesh sqrt(k_i J_mi / r^2)
 * and without backlash simply F_i = k_i d_i + c_i d_i' (linear).
 *     J_mi th_i'' = T_i - r F_i
 * The structure on the carriage is a floating-frame modal model (a table of modes with
 * modal mass m_j, stiffness k_j, damping c_j = 2 zeta_j sqrt(k_j m_j), participation
 * phi_tip_j at the tool tip and phi_car_j at the carriage, i.e. L_j/m_j):
 *     m_j q_j'' + c_j q_j' + k_j q_j = phi_tip_j F_tool - phi_car_j m_j x_c''
 *     m_c x_c'' = F_1 + F_2 - b x_c' + (1 - sum phi_car_j phi_tip_j) F_tool
 *                 + sum phi_car_j (c_j q_j' + k_j q_j)
 *     x_tool = x_c + sum phi_tip_j q_j
 * m_c is the translating mass the modes do not carry. A ram of mass m on a spring, driven by
 * the carriage, is the row (m, k, zeta, phi_tip 1, phi_car 1); a mode seen at the tool tip
 * only has phi_car 0 and adds its compliance there.
 * States x = [th_1, w_1, th_2, w_2, x_c, v_c, q_1, q_1', ..., q_8, q_8'].
 *
 * Firmware: one DriveFirmwareState per motor (fmus/common/drive_firmware.c, prefixes fw1_
 * and fw2_), plus the preload controller (preload.c) between them: its speed offset u is
 * added to the master's velocity offset (CiA 402 0x60B1) and subtracted from the slave's.
 * With pl_follow the slave in CSV takes the master's speed setpoint. */
#include <math.h>
#include <stdio.h>

#include "drive_firmware.h"
#include "model.h"
#include "preload.h"

#define MAX_MODES 8
#define RK4_STABLE 2.5 /* |h lambda| kept below the RK4 limits (2.785 real, 2.83 imaginary) */
/* states */
#define S_TH1 0
#define S_W1 1
#define S_TH2 2
#define S_W2 3
#define S_XC 4
#define S_VC 5
#define S_Q0 6 /* q_j = x[S_Q0 + 2j], q_j' = x[S_Q0 + 2j + 1] */
#define N_STATES (S_Q0 + 2 * MAX_MODES)

typedef struct {
    int n;                     /* modes in use */
    double m[MAX_MODES];       /* kg */
    double k[MAX_MODES];       /* N/m */
    double zeta[MAX_MODES];
    double c[MAX_MODES];       /* N s/m */
    double phi_tip[MAX_MODES];
    double phi_car[MAX_MODES];
    double tool_on_carriage;   /* 1 - sum phi_car phi_tip: share of F_tool on the carriage */
} ModalTable;

typedef struct {
    DriveFirmwareState fw1, fw2;
    PreloadState pl;
    ModalTable modes;
    double c_mesh1, c_mesh2; /* N s/m */
    double torque1_Nm;       /* motor torques held over the current tick (ZOH) */
    double torque2_Nm;
    double F_tool_N;         /* tool-tip force held over the current tick */
} RackPinionData;

const ModelInfo MODEL_INFO = {N_STATES, sizeof(RackPinionData)};

/* The modal table rows as arrays (the variable table holds them as scalars mode<j>_*, so
 * that every row has its own start value in modelDescription.xml). */
static void load_modes(const ModelVariables *v, ModalTable *t) {
    const double *m[MAX_MODES] = {&v->mode1_m, &v->mode2_m, &v->mode3_m, &v->mode4_m,
                                  &v->mode5_m, &v->mode6_m, &v->mode7_m, &v->mode8_m};
    const double *k[MAX_MODES] = {&v->mode1_k, &v->mode2_k, &v->mode3_k, &v->mode4_k,
                                  &v->mode5_k, &v->mode6_k, &v->mode7_k, &v->mode8_k};
    const double *z[MAX_MODES] = {&v->mode1_zeta, &v->mode2_zeta, &v->mode3_zeta,
                                  &v->mode4_zeta, &v->mode5_zeta, &v->mode6_zeta,
                                  &v->mode7_zeta, &v->mode8_zeta};
    const double *pt[MAX_MODES] = {&v->mode1_phi_tip, &v->mode2_phi_tip, &v->mode3_phi_tip,
                                   &v->mode4_phi_tip, &v->mode5_phi_tip, &v->mode6_phi_tip,
                                   &v->mode7_phi_tip, &v->mode8_phi_tip};
    const double *pc[MAX_MODES] = {&v->mode1_phi_carriage, &v->mode2_phi_carriage,
                                   &v->mode3_phi_carriage, &v->mode4_phi_carriage,
                                   &v->mode5_phi_carriage, &v->mode6_phi_carriage,
                                   &v->mode7_phi_carriage, &v->mode8_phi_carriage};
    int j;
    t->n = v->n_modes < 0 ? 0 : (v->n_modes > MAX_MODES ? MAX_MODES : v->n_modes);
    t->tool_on_carriage = 1.0;
    for (j = 0; j < MAX_MODES; j++) {
        t->m[j] = *m[j];
        t->k[j] = *k[j];
        t->zeta[j] = *z[j];
        t->c[j] = (*m[j] > 0.0 && *k[j] > 0.0) ? 2.0 * *z[j] * sqrt(*k[j] * *m[j]) : 0.0;
        t->phi_tip[j] = *pt[j];
        t->phi_car[j] = *pc[j];
        if (j < t->n) t->tool_on_carriage -= *pc[j] * *pt[j];
    }
}

static void prepare(ModelInstance *m) {
    const ModelVariables *v = &m->v;
    RackPinionData *d = (RackPinionData *)m->data;
    const double r2 = v->r_pinion * v->r_pinion;
    load_modes(v, &d->modes);
    /* 2 % of critical for the motor's equivalent mass J/r^2 on the mesh spring */
    d->c_mesh1 = (v->J_m1 > 0.0 && v->k_mesh1 > 0.0 && r2 > 0.0)
                     ? 2.0 * v->zeta_mesh * sqrt(v->k_mesh1 * v->J_m1 / r2) : 0.0;
    d->c_mesh2 = (v->J_m2 > 0.0 && v->k_mesh2 > 0.0 && r2 > 0.0)
                     ? 2.0 * v->zeta_mesh * sqrt(v->k_mesh2 * v->J_m2 / r2) : 0.0;
}

static DriveFirmwareGains fw1_gains(const ModelVariables *v) {
    return DRIVE_FIRMWARE_GAINS(v, fw1_);
}

static DriveFirmwareGains fw2_gains(const ModelVariables *v) {
    return DRIVE_FIRMWARE_GAINS(v, fw2_);
}

static PreloadGains pl_gains(const ModelVariables *v) {
    PreloadGains g;
    g.Kp = v->pl_Kp;
    g.Ti_s = v->pl_Ti;
    g.K_TM = v->pl_K_TM;
    g.K_TS = v->pl_K_TS;
    return g;
}

void model_set_defaults(ModelInstance *m) {
    RackPinionData *d = (RackPinionData *)m->data;
    drive_firmware_reset(&d->fw1);
    drive_firmware_reset(&d->fw2);
    preload_reset(&d->pl);
}

#define REQUIRE(cond, name, value, rule)                                                 \
    if (!(cond)) {                                                                       \
        model_log_error(m, "%s = %g %s", name, (double)(value), rule);                   \
        return false;                                                                    \
    }

bool model_check_parameters(ModelInstance *m) {
    const ModelVariables *v = &m->v;
    const RackPinionData *d = (const RackPinionData *)m->data;
    const ModalTable *t = &d->modes;
    DriveFirmwareGains g1 = fw1_gains(v), g2 = fw2_gains(v);
    PreloadGains gp = pl_gains(v);
    char msg[256], name[32];
    double h, r2, trace_k, trace_c, lambda;
    int j;
    REQUIRE(v->J_m1 > 0.0, "J_m1", v->J_m1, "must be > 0");
    REQUIRE(v->J_m2 > 0.0, "J_m2", v->J_m2, "must be > 0");
    REQUIRE(v->r_pinion > 0.0, "r_pinion", v->r_pinion, "must be > 0");
    REQUIRE(v->k_mesh1 > 0.0, "k_mesh1", v->k_mesh1, "must be > 0");
    REQUIRE(v->k_mesh2 > 0.0, "k_mesh2", v->k_mesh2, "must be > 0");
    REQUIRE(v->zeta_mesh >= 0.0, "zeta_mesh", v->zeta_mesh, "must be >= 0");
    REQUIRE(v->backlash1 >= 0.0, "backlash1", v->backlash1, "must be >= 0");
    REQUIRE(v->backlash2 >= 0.0, "backlash2", v->backlash2, "must be >= 0");
    REQUIRE(v->m_carriage > 0.0, "m_carriage", v->m_carriage, "must be > 0");
    REQUIRE(v->b_guide >= 0.0, "b_guide", v->b_guide, "must be >= 0");
    REQUIRE(v->scale_resolution > 0.0, "scale_resolution", v->scale_resolution, "must be > 0");
    REQUIRE(v->n_modes >= 0 && v->n_modes <= MAX_MODES, "n_modes", v->n_modes,
            "must be in 0..8");
    prepare(m);
    for (j = 0; j < t->n; j++) {
        snprintf(name, sizeof(name), "mode%d_m", j + 1);
        REQUIRE(t->m[j] > 0.0, name, t->m[j], "must be > 0");
        snprintf(name, sizeof(name), "mode%d_k", j + 1);
        REQUIRE(t->k[j] > 0.0, name, t->k[j], "must be > 0");
        snprintf(name, sizeof(name), "mode%d_zeta", j + 1);
        REQUIRE(t->zeta[j] >= 0.0, name, t->zeta[j], "must be >= 0");
    }
    if (!drive_firmware_check_gains(&g1, "fw1_", msg, sizeof(msg)) ||
        !drive_firmware_check_gains(&g2, "fw2_", msg, sizeof(msg)) ||
        !preload_check_gains(&gp, "pl_", msg, sizeof(msg))) {
        model_log_error(m, "%s", msg);
        return false;
    }
    /* Fixed-step RK4 stability, estimated conservatively: M^-1 K has real eigenvalues >= 0,
     * so omega_max^2 <= trace(M^-1 K) (its diagonal, summed below, is exact); the damping
     * rates are bounded the same way by trace(M^-1 C), and |lambda| <= omega_max + that. */
    r2 = v->r_pinion * v->r_pinion;
    trace_k = v->k_mesh1 * r2 / v->J_m1 + v->k_mesh2 * r2 / v->J_m2 +
              (v->k_mesh1 + v->k_mesh2) / v->m_carriage;
    trace_c = d->c_mesh1 * r2 / v->J_m1 + d->c_mesh2 * r2 / v->J_m2 +
              (d->c_mesh1 + d->c_mesh2 + v->b_guide) / v->m_carriage;
    for (j = 0; j < t->n; j++) {
        const double pc2 = t->phi_car[j] * t->phi_car[j];
        trace_k += t->k[j] / t->m[j] + pc2 * t->k[j] / v->m_carriage;
        trace_c += t->c[j] / t->m[j] + pc2 * t->c[j] / v->m_carriage;
    }
    h = v->tick / (double)m->n_substeps;
    lambda = sqrt(trace_k) + trace_c;
    if (h * lambda > RK4_STABLE) {
        model_log_error(m, "the stiffest mode (|lambda| up to %g rad/s from k_mesh, the modal "
                        "table and the masses) is too fast for an RK4 sub-step of %g s "
                        "(h lambda = %.3g > %g): lower max_substep", lambda, h, h * lambda,
                        RK4_STABLE);
        return false;
    }
    return true;
}

/* Force of pinion i on the rack (+x on the carriage), N: spring-damper with dead zone. */
static double mesh_force(double k, double c, double backlash, double d, double dd) {
    double h, f;
    if (backlash <= 0.0) return k * d + c * dd;
    h = 0.5 * backlash;
    if (d > h) {
        f = k * (d - h) + c * dd;
        return f > 0.0 ? f : 0.0; /* a flank pushes, never pulls */
    }
    if (d < -h) {
        f = k * (d + h) + c * dd;
        return f < 0.0 ? f : 0.0;
    }
    return 0.0; /* inside the backlash: no contact */
}

/* Mesh forces, carriage and modal accelerations for state x. */
static void accelerations(const ModelInstance *m, const double *x, double *F1, double *F2,
                          double *a_c, double *qdd) {
    const ModelVariables *v = &m->v;
    const RackPinionData *d = (const RackPinionData *)m->data;
    const ModalTable *t = &d->modes;
    const double r = v->r_pinion;
    double f_c;
    int j;
    *F1 = mesh_force(v->k_mesh1, d->c_mesh1, v->backlash1, r * x[S_TH1] - x[S_XC],
                     r * x[S_W1] - x[S_VC]);
    *F2 = mesh_force(v->k_mesh2, d->c_mesh2, v->backlash2, r * x[S_TH2] - x[S_XC],
                     r * x[S_W2] - x[S_VC]);
    f_c = *F1 + *F2 - v->b_guide * x[S_VC] + t->tool_on_carriage * d->F_tool_N;
    for (j = 0; j < t->n; j++) {
        const double restoring = t->c[j] * x[S_Q0 + 2 * j + 1] + t->k[j] * x[S_Q0 + 2 * j];
        f_c += t->phi_car[j] * restoring;
        qdd[j] = (t->phi_tip[j] * d->F_tool_N - restoring) / t->m[j];
    }
    *a_c = f_c / v->m_carriage;
    for (j = 0; j < t->n; j++) qdd[j] -= t->phi_car[j] * *a_c;
}

void model_derivatives(const ModelInstance *m, const double *x, double *dx) {
    const ModelVariables *v = &m->v;
    const RackPinionData *d = (const RackPinionData *)m->data;
    double F1, F2, a_c, qdd[MAX_MODES];
    int j;
    accelerations(m, x, &F1, &F2, &a_c, qdd);
    dx[S_TH1] = x[S_W1];
    dx[S_W1] = (d->torque1_Nm - v->r_pinion * F1) / v->J_m1;
    dx[S_TH2] = x[S_W2];
    dx[S_W2] = (d->torque2_Nm - v->r_pinion * F2) / v->J_m2;
    dx[S_XC] = x[S_VC];
    dx[S_VC] = a_c;
    for (j = 0; j < MAX_MODES; j++) {
        const int i = S_Q0 + 2 * j;
        if (j < d->modes.n) {
            dx[i] = x[i + 1];
            dx[i + 1] = qdd[j];
        } else {
            dx[i] = dx[i + 1] = 0.0; /* unused rows stay at rest */
        }
    }
}

static void update_outputs(ModelInstance *m) {
    ModelVariables *v = &m->v;
    const RackPinionData *d = (const RackPinionData *)m->data;
    const ModalTable *t = &d->modes;
    const double *x = m->x;
    double F1, F2, a_c, qdd[MAX_MODES];
    double x_tool, v_tool, a_tool;
    int j;
    accelerations(m, x, &F1, &F2, &a_c, qdd);
    x_tool = x[S_XC];
    v_tool = x[S_VC];
    a_tool = a_c;
    for (j = 0; j < t->n; j++) {
        x_tool += t->phi_tip[j] * x[S_Q0 + 2 * j];
        v_tool += t->phi_tip[j] * x[S_Q0 + 2 * j + 1];
        a_tool += t->phi_tip[j] * qdd[j];
    }
    v->theta_m1 = x[S_TH1];
    v->omega_m1 = x[S_W1];
    v->theta_m2 = x[S_TH2];
    v->omega_m2 = x[S_W2];
    v->x_carriage = x[S_XC];
    v->v_carriage = x[S_VC];
    v->a_carriage = a_c;
    v->x_scale = floor(x[S_XC] / v->scale_resolution) * v->scale_resolution;
    v->x_tool = x_tool;
    v->v_tool = v_tool;
    v->a_tool = a_tool;
    v->F_mesh1 = F1;
    v->F_mesh2 = F2;
    v->torque1 = d->torque1_Nm;
    v->torque2 = d->torque2_Nm;
    v->pl_speed_offset = d->pl.u;
    v->pl_torque_error = d->pl.e;
}

static void clear_traces(ModelVariables *v, int from) {
    int j;
    for (j = from; j < N_tr_torque1; j++) {
        v->tr_torque1[j] = v->tr_omega_m1[j] = v->tr_torque2[j] = v->tr_omega_m2[j] = 0.0;
        v->tr_v_carriage[j] = v->tr_a_carriage[j] = v->tr_theta_m1[j] = 0.0;
        v->tr_theta_m2[j] = v->tr_x_scale[j] = v->tr_x_tool[j] = v->tr_a_tool[j] = 0.0;
        v->tr_F_tool[j] = 0.0;
    }
}

void model_initialize(ModelInstance *m) {
    RackPinionData *d = (RackPinionData *)m->data;
    int j;
    for (j = 0; j < MODEL_INFO.n_states; j++) m->x[j] = 0.0;
    prepare(m);
    drive_firmware_reset(&d->fw1);
    drive_firmware_reset(&d->fw2);
    preload_reset(&d->pl);
    d->torque1_Nm = m->v.fw1_enable ? 0.0 : m->v.T_m1;
    d->torque2_Nm = m->v.fw2_enable ? 0.0 : m->v.T_m2;
    d->F_tool_N = m->v.F_tool;
    m->v.fw1_torque_limited = fmi2False;
    m->v.fw2_torque_limited = fmi2False;
    clear_traces(&m->v, 0);
    update_outputs(m);
}

static DriveFirmwareCommand command(int mode, double position_target, double velocity_target,
                                    double torque_target, double velocity_offset,
                                    double torque_offset, int exc_point, const double *exc,
                                    int n_exc) {
    DriveFirmwareCommand c;
    c.mode = mode;
    c.position_target = position_target;
    c.velocity_target = velocity_target;
    c.torque_target_Nm = torque_target;
    c.velocity_offset = velocity_offset;
    c.torque_offset_Nm = torque_offset;
    c.exc_point = exc_point;
    c.exc = exc;
    c.n_exc = n_exc;
    return c;
}

static bool velocity_controlled(int mode) { return mode == FW_MODE_CSV || mode == FW_MODE_CSP; }

/* The torque map of one firmware tick in its velocity offset: tau = a + b offset. Probes a
 * copy of the state with the torque limit lifted (so the map is the linear one). */
static void probe(const DriveFirmwareState *s, const DriveFirmwareGains *g,
                  const DriveFirmwareCommand *c, double theta, double acc, double dt, int k,
                  int n, double *a, double *b) {
    DriveFirmwareState tmp = *s;
    DriveFirmwareGains gl = *g;
    DriveFirmwareCommand cp = *c;
    double t1;
    gl.torque_limit_Nm = HUGE_VAL;
    *a = drive_firmware_tick(&tmp, &gl, &cp, theta, acc, dt, k, n);
    tmp = *s;
    cp.velocity_offset = c->velocity_offset + 1.0;
    t1 = drive_firmware_tick(&tmp, &gl, &cp, theta, acc, dt, k, n);
    *b = t1 - *a;
}

bool model_tick(ModelInstance *m, int k, int n_ticks) {
    ModelVariables *v = &m->v;
    RackPinionData *d = (RackPinionData *)m->data;
    const double dt = m->tick_s;
    DriveFirmwareCommand c1, c2;
    DriveFirmwareGains g1, g2;
    double acc1, acc2, exc1_v = 0.0;
    bool preload_on;
    d->F_tool_N = v->F_tool + (k < N_F_exc ? v->F_exc[k] : 0.0);
    if (!v->fw1_enable) d->torque1_Nm = v->T_m1;
    if (!v->fw2_enable) d->torque2_Nm = v->T_m2;
    if (!v->fw1_enable && !v->fw2_enable) return true;
    c1 = command(v->fw1_mode, v->fw1_position_target, v->fw1_velocity_target,
                 v->fw1_torque_target, v->fw1_velocity_offset, v->fw1_torque_offset,
                 v->fw1_exc_point, v->fw1_exc, N_fw1_exc);
    c2 = command(v->fw2_mode, v->fw2_position_target, v->fw2_velocity_target,
                 v->fw2_torque_target, v->fw2_velocity_offset, v->fw2_torque_offset,
                 v->fw2_exc_point, v->fw2_exc, N_fw2_exc);
    if (k == 0) {
        char msg[256];
        if ((v->fw1_enable && !drive_firmware_check_command(&c1, "fw1_", msg, sizeof(msg))) ||
            (v->fw2_enable && !drive_firmware_check_command(&c2, "fw2_", msg, sizeof(msg)))) {
            model_log_error(m, "%s", msg);
            return false;
        }
        if (v->pl_follow && v->fw2_enable && v->fw2_mode == FW_MODE_CSV &&
            v->fw1_mode == FW_MODE_CSP) {
            model_log_error(m, "fw1_mode = %d (CSP) with pl_follow: the slave follows the "
                            "master's CSV speed setpoint; run the master in CSV (the position "
                            "loop in the CNC) or set pl_follow false", v->fw1_mode);
            return false;
        }
        v->fw1_torque_limited = fmi2False;
        v->fw2_torque_limited = fmi2False;
    }
    if (v->pl_follow && c2.mode == FW_MODE_CSV) {
        /* master-slave coupling: the slave takes the master's speed setpoint */
        if (v->fw1_exc_point == FW_EXC_VELOCITY && k < N_fw1_exc) exc1_v = v->fw1_exc[k];
        c2.velocity_target = (v->fw1_velocity_target + v->fw1_velocity_offset) + exc1_v;
    }
    g1 = fw1_gains(v);
    g2 = fw2_gains(v);
    /* firmware velocity unit per s: a_carriage (m/s^2) / r (m/rad) * feedback_scale; the
     * acceleration at the tick start (update_outputs at the end of the previous tick) */
    acc1 = g1.feedback_scale * v->a_carriage / v->r_pinion;
    acc2 = g2.feedback_scale * v->a_carriage / v->r_pinion;
    preload_on = v->pl_enable && v->fw1_enable && v->fw2_enable &&
                 velocity_controlled(c1.mode) && velocity_controlled(c2.mode);
    if (preload_on) {
        const PreloadGains gp = pl_gains(v);
        double a1, b1, a2, b2, u;
        probe(&d->fw1, &g1, &c1, m->x[S_TH1], acc1, dt, k, n_ticks, &a1, &b1);
        probe(&d->fw2, &g2, &c2, m->x[S_TH2], acc2, dt, k, n_ticks, &a2, &b2);
        u = preload_solve(&d->pl, &gp, v->pl_M_T, a1, b1, a2, b2, dt);
        c1.velocity_offset = c1.velocity_offset + u;
        c2.velocity_offset = c2.velocity_offset - u;
        d->torque1_Nm = drive_firmware_tick(&d->fw1, &g1, &c1, m->x[S_TH1], acc1, dt, k, n_ticks);
        d->torque2_Nm = drive_firmware_tick(&d->fw2, &g2, &c2, m->x[S_TH2], acc2, dt, k, n_ticks);
        preload_commit(&d->pl, &gp, d->fw1.limited || d->fw2.limited, dt);
    } else {
        preload_reset(&d->pl);
        if (v->fw1_enable) {
            d->torque1_Nm = drive_firmware_tick(&d->fw1, &g1, &c1, m->x[S_TH1], acc1, dt, k,
                                                n_ticks);
        }
        if (v->fw2_enable) {
            d->torque2_Nm = drive_firmware_tick(&d->fw2, &g2, &c2, m->x[S_TH2], acc2, dt, k,
                                                n_ticks);
        }
    }
    if (v->fw1_enable && d->fw1.limited) v->fw1_torque_limited = fmi2True;
    if (v->fw2_enable && d->fw2.limited) v->fw2_torque_limited = fmi2True;
    return true;
}

bool model_outputs(ModelInstance *m, int k, int n_ticks) {
    ModelVariables *v = &m->v;
    const RackPinionData *d = (const RackPinionData *)m->data;
    update_outputs(m);
    if (k >= 0 && k < N_tr_torque1) {
        v->tr_torque1[k] = v->torque1;
        v->tr_omega_m1[k] = v->omega_m1;
        v->tr_torque2[k] = v->torque2;
        v->tr_omega_m2[k] = v->omega_m2;
        v->tr_v_carriage[k] = v->v_carriage;
        v->tr_a_carriage[k] = v->a_carriage;
        v->tr_theta_m1[k] = v->theta_m1;
        v->tr_theta_m2[k] = v->theta_m2;
        v->tr_x_scale[k] = v->x_scale;
        v->tr_x_tool[k] = v->x_tool;
        v->tr_a_tool[k] = v->a_tool;
        v->tr_F_tool[k] = d->F_tool_N;
    }
    if (k == n_ticks - 1) clear_traces(v, n_ticks);
    return true;
}
