/* Electrohydraulic CNC press brake plant (docs/physics.md §3, textbook §6.7).
 *
 * Two servovalve-controlled differential cylinders Y1 (at -span/2) and Y2 (at +span/2)
 * carry one rigid ram with heave and tilt. y is measured DOWNWARDS from the top of the
 * stroke (0 .. L); forces are + down; pressures are gauge, Pa.
 *
 * States x (14):
 *   0 z, 1 th, 2 z', 3 th'     ram heave (m) and tilt (rad): y1,2 = z -/+ (span/2) sin th
 *   4+2i xv_i, 5+2i xv_i'      spool of side i = 0, 1 (normalised)
 *   8+2i pA_i, 9+2i pB_i       cap- and rod-side pressures (Pa)
 *   12 p                       supply (accumulator) pressure (Pa)
 *   13 eps                     pump displacement fraction
 *
 * Per side (docs/physics.md §3 "Model, per cylinder"):
 *   spool    xv'' = w_v^2 (sat(u) - xv) - 2 zeta_v w_v xv',  metering opening x = sat(xv)
 *   flows    ssqrt(d) = d / (d^2 + dp_lin^2)^(1/4): sgn(d) sqrt|d| for |d| >> dp_lin,
 *            linear (slope 1/sqrt(dp_lin)) below, smooth everywhere
 *            x >= 0: Q_A = K x ssqrt(p - pA),    B returns to N = tank
 *            x <  0: Q_A = K x ssqrt(pA - p_T),  B is fed from N = supply
 *   B line   servovalve edge K|x| in series with the counterbalance valve K_c (two
 *            square-law orifices in series: K_eq = K|x| K_c / sqrt((K|x|)^2 + K_c^2)),
 *            Q_intoB = K_eq ssqrt(p_N - pB). K_c = K_cbv (s + (1 - s) w): the pilot-
 *            operated poppet opens s = smoothstep((pB + r pA - p_crack)/band) for flow out
 *            of B; its free-flow check (w -> 1 for flow into B) bypasses it.
 *   leakage  Q_L = C_i (pA - pB)
 *   chambers pA' = beta_e(pA)/(V0_A + A_A y)       (Q_A - A_A y' - Q_L)
 *            pB' = beta_e(pB)/(V0_B + A_B (L - y)) (Q_intoB + A_B y' + Q_L)
 *            beta_e(p) = beta s^2/(s^2 + 0.5 bar^2), s = smooth max(p - p_vap, 0): the oil
 *            softens (released air) as it nears vacuum, so no pressure falls below -1 bar
 *   force    F = pA A_A - pB A_B - F_c tanh(y'/v_s) - b y' - F_bend + F_stop + F_ext
 *   bending  d = y - sheet_top > 0: F_b (1 - exp(-d/delta_0))(1 + h d/delta_h) while
 *            loading (d >= d_max); unloading elastic, max(0, F(d_max) - k_u (d_max - d)).
 *            d_max is the deepest penetration so far, sampled at the end of each tick.
 * Ram (Lagrange with coordinates z, th; mass matrix diag(2 m_side, J)):
 *   2 m_side z'' = F_1 + F_2 + 2 m_side g
 *   J th''       = (span/2) cos th (F_2 - F_1) + T_tilt_stop
 * Supply: C(p) p' = Q_pump - sum_i Q_P,i - Q_relief - Q_dump,
 *   C = V_line/beta_e(p) + V_g/(n p) (accumulator gas V_g = V0 (p0/p)^(1/n) for p > p0; the
 *   bladder seats below p0), Q_P,i = flow from supply into valve i's P port,
 *   eps' = (eps_cmd - eps)/tau, eps_cmd = pump_enable sat01((p_s - p)/band) (pressure
 *   compensator), Q_pump = Q_max max(eps, 0) through the check valve (no reverse flow:
 *   a stopped pump keeps the accumulator charged), Q_relief = Q_rmax sat01((p - p_relief)
 *   /band_r), Q_dump = supply_dump K_dump ssqrt(p - p_T).
 * End stops: one-sided springs k_stop at y = 0 and y = L, k_tilt_stop beyond |th| =
 *   tilt_stop; their dampers ramp in over the first 10 um (10 urad) so the force stays
 *   continuous at contact.
 * Firmware: with hy<i>_enable the hydraulic axis controller of side i
 *   (hydraulic_axis.c, prefixes hy1_ / hy2_) computes the valve command once per tick in
 *   model_tick from the encoder and chamber pressures at the tick start; it replaces the
 *   input u<i>, held (ZOH) over the tick. Off by default.
 *
 * Solver: the glue's fixed-step classic RK4 with n = ceil(tick/max_substep) sub-steps per
 * tick; default max_substep = 62.5 us, n = 2. Why (defaults; bounds computed in
 * model_check_parameters, which refuses parameters giving h |lambda| > 2.5):
 *   - the stiffest eigenvalue is a chamber at a stroke end (V = V0 = 0.5 L) with its
 *     orifice in the linearised range: beta K_valve/(sqrt(dp_lin) V0) = 1.35e4 1/s, so
 *     h lambda = 0.84 (RK4 is stable to 2.785 on the real axis: 3.3x margin; n = 1 would
 *     still be stable at 1.69);
 *   - end stops, friction and bending stiffness bound the ram at |lambda| < 8.1e3 1/s
 *     (0.51); the supply line with the accumulator empty at 9.9e3 1/s (0.62); the spool
 *     at 534 rad/s;
 *   - the hydraulic mode (521 rad/s, zeta ~ 0.01) sees h w = 0.033: RK4 detunes it by
 *     ~1e-8 (relative) and damps it by ~1e-11 per step, so the lightly damped mode is
 *     neither damped nor detuned by the solver.
 * The results converge (tests/test_fmu_pressbrake.py): h, h/2 and h/4 agree to 0.03 um in
 * position and 0.01 bar in pressure through end-stop impacts, stall and reversal, and the
 * default matches a Radau (implicit, rtol 1e-10) reference of the same equations to
 * 0.4 um. An implicit scheme would allow one step per tick, but a Newton iteration on the
 * 14 x 14 Jacobian costs more than the 8 explicit evaluations (about 1.3 us per tick in
 * all, ~100x real time for the FMU alone, benchmarks/bench_pressbrake_fmu.py). */
#include <math.h>

#include "hydraulic_axis.h"
#include "model.h"

#define PI 3.141592653589793
#define TWO_PI 6.283185307179586
#define RK4_STABLE 2.5           /* |h lambda| kept below RK4's real-axis limit 2.785 */
#define P_VAPOUR_PA (-1.0e5)     /* gauge pressure of (near) vacuum */
#define P_AIR_KNEE_PA 0.5e5      /* the oil is half as stiff this far above vapour */
#define P_AIR_SMOOTH_PA 1.0e4    /* rounding of max(p - p_vap, 0) */
#define ACC_BLEND_PA 1.0e5       /* the bladder seats over this band above p0 */
#define STOP_RAMP_M 10e-6        /* end-stop damping ramps in over this penetration */
#define TILT_RAMP_RAD 10e-6      /* tilt-stop damping ramps in over this angle */
#define V_MIN_FRACTION 0.1       /* chamber volume floor, fraction of the dead volume */
#define STOP_OVERRUN_M 1e-3      /* a stop overrun by more than this is a failure */
#define P_MAX_PA 1e9             /* pressures beyond 10 kbar mean a diverging model */

enum {
    S_Z, S_TH, S_ZD, S_THD,
    S_XV1, S_XVD1, S_XV2, S_XVD2,
    S_PA1, S_PB1, S_PA2, S_PB2,
    S_PS, S_EPS,
    N_STATES
};

typedef struct {
    double delta_max[2]; /* deepest sheet penetration per side so far, m */
    /* derived from the parameters in model_initialize */
    double A_A, A_B;     /* piston areas, m^2 */
    double omega_v;      /* spool natural frequency, rad/s */
    double mass;         /* whole ram 2 m_side, kg */
    double half_span;    /* m */
    double pA0, pB0;     /* initial (holding) pressures, Pa */
    /* hydraulic axis firmware (hydraulic_axis.c), one per side, when hy<i>_enable */
    HydraulicAxisState hy[2];
    double hy_u[2];      /* valve commands the firmware holds over the current tick */
} PressBrakeData;

/* Quantities the outputs report (filled by evaluate when asked). */
typedef struct {
    double y[2], v[2], F_hyd[2], F_bend[2], F_stop[2], cbv_open[2];
    double Q_pump, V_acc;
} Aux;

const ModelInfo MODEL_INFO = {N_STATES, sizeof(PressBrakeData)};

static double sat(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }

static double smoothstep(double s) {
    if (s <= 0.0) return 0.0;
    if (s >= 1.0) return 1.0;
    return s * s * (3.0 - 2.0 * s);
}

/* sgn(dp) sqrt(|dp|), linearised smoothly below ~dp_lin (lin2 = dp_lin^2). */
static double ssqrt(double dp, double lin2) { return dp / sqrt(sqrt(dp * dp + lin2)); }

/* Effective bulk modulus: beta, softening towards vacuum (cavitation guard). */
static double beta_eff(double beta, double p) {
    const double s = p - P_VAPOUR_PA;
    const double sp = 0.5 * (s + sqrt(s * s + P_AIR_SMOOTH_PA * P_AIR_SMOOTH_PA));
    const double sp2 = sp * sp;
    return beta * sp2 / (sp2 + P_AIR_KNEE_PA * P_AIR_KNEE_PA);
}

/* One-sided contact: force magnitude >= 0 for penetration pen and approach speed vin. */
static double stop_force(double pen, double vin, double k, double c, double ramp) {
    double f;
    if (pen <= 0.0) return 0.0;
    f = k * pen + c * vin * (pen < ramp ? pen / ramp : 1.0);
    return f > 0.0 ? f : 0.0;
}

/* Sheet load on loading (docs/physics.md §3 F_bend), N. */
static double bend_loading(const ModelVariables *v, double delta) {
    return v->F_b * (1.0 - exp(-delta / v->delta_0)) * (1.0 + v->bend_hardening * delta / v->delta_h);
}

/* Sheet load with elastic unloading from the deepest penetration delta_max, N (>= 0). */
static double bend_force(const ModelVariables *v, double delta, double delta_max) {
    double f;
    if (delta <= 0.0 || v->F_b == 0.0) return 0.0;
    if (delta >= delta_max) return bend_loading(v, delta);
    f = bend_loading(v, delta_max) - v->k_sheet_unload * (delta_max - delta);
    return f > 0.0 ? f : 0.0;
}

/* Gas volume of the accumulator at pressure p (V0 at and below the precharge), m^3. */
static double gas_volume(const ModelVariables *v, double p) {
    return p > v->acc_p0 ? v->acc_V0 * pow(v->acc_p0 / p, 1.0 / v->acc_n) : v->acc_V0;
}

/* The right-hand side; aux (may be NULL) receives the reported intermediate values. */
static void evaluate(const ModelInstance *m, const double *x, double *dx, Aux *aux) {
    const ModelVariables *v = &m->v;
    const PressBrakeData *d = (const PressBrakeData *)m->data;
    const double sth = sin(x[S_TH]), cth = cos(x[S_TH]);
    const double hs = d->half_span;
    const double p = x[S_PS];
    const double lin2 = v->dp_lin * v->dp_lin;
    const double w2 = d->omega_v * d->omega_v;
    /* the valve command: the embedded firmware's (ZOH over the tick) or the input */
    const double u[2] = {v->hy1_enable ? d->hy_u[0] : v->u1, v->hy2_enable ? d->hy_u[1] : v->u2};
    const double f_ext[2] = {v->F_ext1, v->F_ext2};
    double force[2];
    double q_draw = 0.0; /* flow from the supply into both valves' P ports */
    double pen, torque, eps_cmd, q_pump, q_relief, q_dump, c_acc, vg, cap;
    int i;
    for (i = 0; i < 2; i++) {
        const double side = i == 0 ? -1.0 : 1.0;
        const double y = x[S_Z] + side * hs * sth;
        const double vel = x[S_ZD] + side * hs * cth * x[S_THD];
        const double xv = x[S_XV1 + 2 * i], xvd = x[S_XVD1 + 2 * i];
        const double pA = x[S_PA1 + 2 * i], pB = x[S_PB1 + 2 * i];
        const double open = sat(xv, -1.0, 1.0);
        const double kv = v->K_valve * fabs(open);
        double q_a, q_b, p_node, dp_b, k_eq, s_open = 1.0, q_l, v_a, v_b, f_hyd, fric, f_bend;
        double f_stop;
        dx[S_XV1 + 2 * i] = xvd;
        dx[S_XVD1 + 2 * i] = w2 * (sat(u[i], -1.0, 1.0) - xv) - 2.0 * v->zeta_valve * d->omega_v * xvd;
        if (open >= 0.0) {
            q_a = kv * ssqrt(p - pA, lin2);
            p_node = v->p_T;
        } else {
            q_a = -kv * ssqrt(pA - v->p_T, lin2);
            p_node = p;
        }
        dp_b = p_node - pB; /* > 0: flow into B */
        if (v->cbv_enable) {
            const double w = 0.5 * (1.0 + dp_b / sqrt(dp_b * dp_b + lin2));
            double k_c, den;
            s_open = smoothstep((pB + v->cbv_pilot_ratio * pA - v->cbv_p_crack) / v->cbv_p_band);
            k_c = v->K_cbv * (s_open + (1.0 - s_open) * w);
            den = kv * kv + k_c * k_c;
            k_eq = den > 0.0 ? kv * k_c / sqrt(den) : 0.0;
        } else {
            k_eq = kv;
        }
        q_b = k_eq * ssqrt(dp_b, lin2);
        q_draw += open >= 0.0 ? q_a : q_b;
        q_l = v->C_i * (pA - pB);
        v_a = fmax(v->V0_A + d->A_A * y, V_MIN_FRACTION * v->V0_A);
        v_b = fmax(v->V0_B + d->A_B * (v->stroke - y), V_MIN_FRACTION * v->V0_B);
        dx[S_PA1 + 2 * i] = beta_eff(v->beta, pA) / v_a * (q_a - d->A_A * vel - q_l);
        dx[S_PB1 + 2 * i] = beta_eff(v->beta, pB) / v_b * (q_b + d->A_B * vel + q_l);
        f_hyd = pA * d->A_A - pB * d->A_B;
        /* tanh only with Coulomb friction: it is among the dearest terms */
        fric = v->b_visc * vel + (v->F_c != 0.0 ? v->F_c * tanh(vel / v->v_s) : 0.0);
        f_bend = bend_force(v, y - v->sheet_top, d->delta_max[i]);
        f_stop = stop_force(-y, -vel, v->k_stop, v->c_stop, STOP_RAMP_M) -
                 stop_force(y - v->stroke, vel, v->k_stop, v->c_stop, STOP_RAMP_M);
        force[i] = f_hyd - fric - f_bend + f_stop + f_ext[i];
        if (aux != NULL) {
            aux->y[i] = y;
            aux->v[i] = vel;
            aux->F_hyd[i] = f_hyd;
            aux->F_bend[i] = f_bend;
            aux->F_stop[i] = f_stop;
            aux->cbv_open[i] = s_open;
        }
    }
    /* ram: the tilt stop acts beyond |th| = tilt_stop, restoring */
    pen = fabs(x[S_TH]) - v->tilt_stop;
    torque = x[S_TH] >= 0.0
                 ? -stop_force(pen, x[S_THD], v->k_tilt_stop, v->c_tilt_stop, TILT_RAMP_RAD)
                 : stop_force(pen, -x[S_THD], v->k_tilt_stop, v->c_tilt_stop, TILT_RAMP_RAD);
    dx[S_Z] = x[S_ZD];
    dx[S_TH] = x[S_THD];
    dx[S_ZD] = (force[0] + force[1]) / d->mass + v->g;
    dx[S_THD] = (hs * cth * (force[1] - force[0]) + torque) / v->J_ram;

    /* supply: pressure-compensated pump behind a check valve, accumulator, relief, dump */
    eps_cmd = v->pump_enable ? sat((v->p_s - p) / v->pump_dp_band, 0.0, 1.0) : 0.0;
    dx[S_EPS] = (eps_cmd - x[S_EPS]) / v->pump_tau;
    q_pump = v->pump_Q_max * fmax(x[S_EPS], 0.0);
    q_relief = v->relief_Q_max * sat((p - v->p_relief) / v->relief_dp_band, 0.0, 1.0);
    q_dump = v->supply_dump ? v->K_dump * ssqrt(p - v->p_T, lin2) : 0.0;
    vg = gas_volume(v, p);
    /* gas compliance dV/dp = V_g/(n p) while the bladder is off its seat */
    c_acc = p > v->acc_p0 ? smoothstep((p - v->acc_p0) / ACC_BLEND_PA) * vg / (v->acc_n * p) : 0.0;
    cap = v->V_line / beta_eff(v->beta, p) + c_acc;
    dx[S_PS] = (q_pump - q_draw - q_relief - q_dump) / cap;
    if (aux != NULL) {
        aux->Q_pump = q_pump;
        aux->V_acc = v->acc_V0 - vg;
    }
}

void model_derivatives(const ModelInstance *m, const double *x, double *dx) {
    evaluate(m, x, dx, NULL);
}

void model_set_defaults(ModelInstance *m) {
    PressBrakeData *d = (PressBrakeData *)m->data;
    d->delta_max[0] = d->delta_max[1] = 0.0;
}

#define REQUIRE(cond, name, value, rule)                                                 \
    if (!(cond)) {                                                                       \
        model_log_error(m, "%s = %g %s", name, (double)(value), rule);                   \
        return false;                                                                    \
    }

#define POSITIVE(name) REQUIRE(v->name > 0.0, #name, v->name, "must be > 0")
#define NON_NEGATIVE(name) REQUIRE(v->name >= 0.0, #name, v->name, "must be >= 0")

/* Refuse a sub-step h for which RK4 would be unstable on an eigenvalue of size lambda. */
#define STABLE(lambda, what)                                                             \
    if (h * (lambda) > RK4_STABLE) {                                                     \
        model_log_error(m, "%s gives |lambda| = %.4g 1/s: too stiff for an RK4 sub-step "  \
                        "of %g s (h lambda = %.3g > %g); lower max_substep",             \
                        what, (double)(lambda), h, h * (lambda), RK4_STABLE);            \
        return false;                                                                    \
    }

bool model_check_parameters(ModelInstance *m) {
    const ModelVariables *v = &m->v;
    double a_a, a_b, hs, inv_m, lin, lambda, h, k_side, slope, hold;
    POSITIVE(p_s);
    NON_NEGATIVE(p_T);
    REQUIRE(v->p_T < v->p_s, "p_T", v->p_T, "must be below the supply setting p_s");
    POSITIVE(rho);
    POSITIVE(beta);
    POSITIVE(K_valve);
    POSITIVE(C_d);
    POSITIVE(f_valve);
    POSITIVE(zeta_valve);
    POSITIVE(dp_lin);
    POSITIVE(d_bore);
    POSITIVE(d_rod);
    REQUIRE(v->d_rod < v->d_bore, "d_rod", v->d_rod, "must be smaller than d_bore");
    POSITIVE(stroke);
    POSITIVE(V0_A);
    POSITIVE(V0_B);
    NON_NEGATIVE(C_i);
    POSITIVE(m_side);
    POSITIVE(J_ram);
    POSITIVE(span);
    REQUIRE(isfinite(v->g), "g", v->g, "must be finite");
    NON_NEGATIVE(F_c);
    NON_NEGATIVE(b_visc);
    POSITIVE(v_s);
    NON_NEGATIVE(F_b);
    POSITIVE(delta_0);
    NON_NEGATIVE(bend_hardening);
    POSITIVE(delta_h);
    /* the unloading line must not cross above the loading curve: k_u >= its max slope */
    slope = v->F_b * (1.0 / v->delta_0 + v->bend_hardening / v->delta_h);
    if (!(v->k_sheet_unload >= slope)) {
        model_log_error(m, "k_sheet_unload = %g N/m must be >= the bending load's largest "
                        "slope F_b (1/delta_0 + bend_hardening/delta_h) = %g N/m",
                        v->k_sheet_unload, slope);
        return false;
    }
    POSITIVE(k_stop);
    NON_NEGATIVE(c_stop);
    REQUIRE(v->tilt_stop > 0.0 && v->tilt_stop < 0.25 * PI, "tilt_stop", v->tilt_stop,
            "rad must be in (0, pi/4)");
    POSITIVE(k_tilt_stop);
    NON_NEGATIVE(c_tilt_stop);
    POSITIVE(pump_Q_max);
    POSITIVE(pump_dp_band);
    POSITIVE(pump_tau);
    POSITIVE(acc_V0);
    POSITIVE(acc_p0);
    REQUIRE(v->acc_p0 < v->p_s, "acc_p0", v->acc_p0,
            "Pa must be below the supply setting p_s (else the accumulator holds no oil)");
    REQUIRE(v->acc_n >= 1.0 && v->acc_n <= 1.67, "acc_n", v->acc_n, "must be in [1, 1.67]");
    POSITIVE(V_line);
    REQUIRE(v->p_relief > v->p_s, "p_relief", v->p_relief, "Pa must be above p_s");
    NON_NEGATIVE(relief_Q_max);
    POSITIVE(relief_dp_band);
    NON_NEGATIVE(K_dump);
    POSITIVE(cbv_p_crack);
    NON_NEGATIVE(cbv_pilot_ratio);
    POSITIVE(cbv_p_band);
    POSITIVE(K_cbv);
    POSITIVE(encoder_resolution);
    REQUIRE(v->y1_start >= 0.0 && v->y1_start <= v->stroke, "y1_start", v->y1_start,
            "m must lie within the stroke [0, stroke]");
    REQUIRE(v->y2_start >= 0.0 && v->y2_start <= v->stroke, "y2_start", v->y2_start,
            "m must lie within the stroke [0, stroke]");
    if (!(fabs(v->y2_start - v->y1_start) <= v->span * sin(v->tilt_stop))) {
        model_log_error(m, "y2_start - y1_start = %g m exceeds the tilt stop: |.| <= span "
                        "sin(tilt_stop) = %g m", v->y2_start - v->y1_start,
                        v->span * sin(v->tilt_stop));
        return false;
    }
    a_a = 0.25 * PI * v->d_bore * v->d_bore;
    a_b = a_a - 0.25 * PI * v->d_rod * v->d_rod;
    /* holding the ram's weight at rest needs pB = (pA A_A + m g)/A_B <= p_s with pA >= p_T */
    hold = (v->p_T * a_a + v->m_side * v->g) / a_b;
    if (!(hold <= v->p_s)) {
        model_log_error(m, "m_side = %g kg needs a rod-side holding pressure of %g Pa, above "
                        "p_s = %g Pa", v->m_side, hold, v->p_s);
        return false;
    }

    /* Stability of the fixed-step RK4 (see the header): bound the fastest eigenvalues. */
    h = v->tick / (double)m->n_substeps;
    lin = 1.0 / sqrt(v->dp_lin);
    hs = 0.5 * v->span;
    inv_m = fmax(1.0 / v->m_side, 2.0 * hs * hs / v->J_ram); /* heave or tilt, per side */
    lambda = v->beta * (v->K_valve * lin + v->C_i) / fmin(v->V0_A, v->V0_B);
    STABLE(lambda, "a chamber (beta, K_valve, dp_lin, V0_A/V0_B)");
    k_side = v->beta * (a_a * a_a / v->V0_A + a_b * a_b / v->V0_B) + v->k_stop +
             v->k_sheet_unload;
    lambda = sqrt(k_side * inv_m + v->k_tilt_stop / v->J_ram) +
             (v->c_stop + v->F_c / v->v_s + v->b_visc) * inv_m + v->c_tilt_stop / v->J_ram;
    STABLE(lambda, "the ram on its stiffest springs and dampers (beta, k_stop, "
                   "k_sheet_unload, k_tilt_stop, c_stop, F_c/v_s, m_side, J_ram)");
    lambda = TWO_PI * v->f_valve * fmax(1.0, 2.0 * v->zeta_valve);
    STABLE(lambda, "the servovalve spool (f_valve, zeta_valve)");
    lambda = v->beta / v->V_line *
                 ((2.0 * v->K_valve + v->K_dump) * lin + v->pump_Q_max / v->pump_dp_band +
                  v->relief_Q_max / v->relief_dp_band) +
             1.0 / v->pump_tau;
    STABLE(lambda, "the supply line with the accumulator empty (beta, V_line, K_dump, "
                   "pump_Q_max/pump_dp_band, relief, pump_tau)");
    return true;
}

static void update_outputs(ModelInstance *m) {
    ModelVariables *v = &m->v;
    double dx[N_STATES];
    Aux aux;
    evaluate(m, m->x, dx, &aux);
    v->y1 = aux.y[0];
    v->y2 = aux.y[1];
    v->v1 = aux.v[0];
    v->v2 = aux.v[1];
    v->heave = m->x[S_Z];
    v->tilt = m->x[S_TH];
    v->v_heave = m->x[S_ZD];
    v->tilt_rate = m->x[S_THD];
    v->pA1 = m->x[S_PA1];
    v->pB1 = m->x[S_PB1];
    v->pA2 = m->x[S_PA2];
    v->pB2 = m->x[S_PB2];
    v->p_supply = m->x[S_PS];
    v->xv1 = m->x[S_XV1];
    v->xv2 = m->x[S_XV2];
    v->F_bend1 = aux.F_bend[0];
    v->F_bend2 = aux.F_bend[1];
    v->y1_enc = floor(v->y1 / v->encoder_resolution) * v->encoder_resolution;
    v->y2_enc = floor(v->y2 / v->encoder_resolution) * v->encoder_resolution;
    v->F_hyd1 = aux.F_hyd[0];
    v->F_hyd2 = aux.F_hyd[1];
    v->F_stop1 = aux.F_stop[0];
    v->F_stop2 = aux.F_stop[1];
    v->cbv_open1 = aux.cbv_open[0];
    v->cbv_open2 = aux.cbv_open[1];
    v->Q_pump = aux.Q_pump;
    v->V_acc = aux.V_acc;
    v->valve_area = v->K_valve / (v->C_d * sqrt(2.0 / v->rho));
    v->valve_Q_rated = v->K_valve * sqrt(35e5); /* 70 bar across the valve, half per edge */
}

/* Gains of side i's hydraulic axis firmware (hy1_ / hy2_ parameters, plant areas). */
static HydraulicAxisGains hy_gains(const ModelVariables *v, const PressBrakeData *d, int i) {
    HydraulicAxisGains g;
    g.Kv = i == 0 ? v->hy1_Kv : v->hy2_Kv;
    g.Ki = i == 0 ? v->hy1_Ki : v->hy2_Ki;
    g.K_valve = i == 0 ? v->hy1_K_valve : v->hy2_K_valve;
    g.p_supply_Pa = i == 0 ? v->hy1_p_supply_nom : v->hy2_p_supply_nom;
    g.dp_min_Pa = i == 0 ? v->hy1_dp_min : v->hy2_dp_min;
    g.K_dpf_per_N = i == 0 ? v->hy1_K_dpf : v->hy2_K_dpf;
    g.tau_dpf_s = i == 0 ? v->hy1_tau_dpf : v->hy2_tau_dpf;
    g.e_band_m = i == 0 ? v->hy1_e_band : v->hy2_e_band;
    g.K_pl_per_Pa = i == 0 ? v->hy1_K_pl : v->hy2_K_pl;
    g.p_limit_Pa = i == 0 ? v->hy1_p_limit : v->hy2_p_limit;
    g.A_A_m2 = d->A_A;
    g.A_B_m2 = d->A_B;
    return g;
}

/* The firmware outputs of the last tick (hy<i>_valve, _position_error, _force). */
static void hy_outputs(ModelInstance *m) {
    ModelVariables *v = &m->v;
    const PressBrakeData *d = (const PressBrakeData *)m->data;
    v->hy1_valve = d->hy[0].valve;
    v->hy1_position_error = d->hy[0].position_error_m;
    v->hy1_force = d->hy[0].force_N;
    v->hy2_valve = d->hy[1].valve;
    v->hy2_position_error = d->hy[1].position_error_m;
    v->hy2_force = d->hy[1].force_N;
}

void model_initialize(ModelInstance *m) {
    const ModelVariables *v = &m->v;
    PressBrakeData *d = (PressBrakeData *)m->data;
    const double ratio = (v->y2_start - v->y1_start) / v->span;
    int i;
    d->A_A = 0.25 * PI * v->d_bore * v->d_bore;
    d->A_B = d->A_A - 0.25 * PI * v->d_rod * v->d_rod;
    d->omega_v = TWO_PI * v->f_valve;
    d->mass = 2.0 * v->m_side;
    d->half_span = 0.5 * v->span;
    /* At rest, holding the weight with the (zero-lap) valve near null: leakage makes the
     * two metering drops equal, pA + pB = p_s + p_T, and pA A_A - pB A_B + m g = 0. */
    d->pA0 = ((v->p_s + v->p_T) * d->A_B - v->m_side * v->g) / (d->A_A + d->A_B);
    if (d->pA0 < v->p_T) d->pA0 = v->p_T;
    d->pB0 = (d->pA0 * d->A_A + v->m_side * v->g) / d->A_B;
    for (i = 0; i < MODEL_INFO.n_states; i++) m->x[i] = 0.0;
    m->x[S_Z] = 0.5 * (v->y1_start + v->y2_start);
    m->x[S_TH] = asin(sat(ratio, -1.0, 1.0));
    m->x[S_PA1] = m->x[S_PA2] = d->pA0;
    m->x[S_PB1] = m->x[S_PB2] = d->pB0;
    m->x[S_PS] = v->p_s; /* accumulator charged, pump at zero displacement */
    d->delta_max[0] = fmax(v->y1_start - v->sheet_top, 0.0);
    d->delta_max[1] = fmax(v->y2_start - v->sheet_top, 0.0);
    for (i = 0; i < 2; i++) {
        hydraulic_axis_reset(&d->hy[i]);
        d->hy_u[i] = 0.0;
    }
    hy_outputs(m);
    update_outputs(m);
}

bool model_tick(ModelInstance *m, int k, int n_ticks) {
    /* Inputs are held (ZOH) over the doStep and read directly by the derivatives; the glue
     * has already refused non-finite values when they were set. With hy<i>_enable the
     * side's firmware computes its valve command here, once per tick, from the encoder and
     * the chamber pressures at the tick start (the same values the outputs y<i>_enc,
     * pA<i>, pB<i> report after a one-tick doStep, so the Python twin sees the same). */
    ModelVariables *v = &m->v;
    PressBrakeData *d = (PressBrakeData *)m->data;
    const bool enable[2] = {v->hy1_enable, v->hy2_enable};
    const char *const prefix[2] = {"hy1_", "hy2_"};
    double *const trace[2] = {v->hy1_tr_valve, v->hy2_tr_valve};
    fmi2Boolean *const limit_flag[2] = {&v->hy1_limit_active, &v->hy2_limit_active};
    const double sth = sin(m->x[S_TH]);
    int i, j;
    if (!enable[0] && !enable[1]) return true;
    for (i = 0; i < 2; i++) {
        const double side = i == 0 ? -1.0 : 1.0;
        const double y = m->x[S_Z] + side * d->half_span * sth;
        const double y_enc = floor(y / v->encoder_resolution) * v->encoder_resolution;
        HydraulicAxisGains g;
        HydraulicAxisCommand c;
        if (!enable[i]) continue;
        g = hy_gains(v, d, i);
        c.mode = i == 0 ? v->hy1_mode : v->hy2_mode;
        c.position_target_m = i == 0 ? v->hy1_position_target : v->hy2_position_target;
        c.force_limit_N = i == 0 ? v->hy1_force_limit : v->hy2_force_limit;
        if (k == 0) {
            char msg[256];
            if (!hydraulic_axis_check_gains(&g, prefix[i], msg, sizeof(msg)) ||
                !hydraulic_axis_check_command(&c, prefix[i], msg, sizeof(msg))) {
                model_log_error(m, "%s", msg);
                return false;
            }
            *limit_flag[i] = fmi2False;
            for (j = 0; j < N_hy1_tr_valve; j++) trace[i][j] = 0.0;
        }
        d->hy_u[i] = hydraulic_axis_tick(&d->hy[i], &g, &c, y_enc, m->x[S_PA1 + 2 * i],
                                         m->x[S_PB1 + 2 * i], m->tick_s, k, n_ticks);
        if (d->hy[i].limited) *limit_flag[i] = fmi2True;
        if (k < N_hy1_tr_valve) trace[i][k] = d->hy_u[i];
    }
    hy_outputs(m);
    return true;
}

bool model_outputs(ModelInstance *m, int k, int n_ticks) {
    ModelVariables *v = &m->v;
    PressBrakeData *d = (PressBrakeData *)m->data;
    const double p[5] = {m->x[S_PA1], m->x[S_PB1], m->x[S_PA2], m->x[S_PB2], m->x[S_PS]};
    static const char *const p_names[5] = {"pA1", "pB1", "pA2", "pB2", "p_supply"};
    int i;
    (void)k;
    (void)n_ticks;
    update_outputs(m);
    /* the sheet remembers its deepest penetration (plastic bend), sampled per tick */
    d->delta_max[0] = fmax(d->delta_max[0], v->y1 - v->sheet_top);
    d->delta_max[1] = fmax(d->delta_max[1], v->y2 - v->sheet_top);
    if (v->y1 < -STOP_OVERRUN_M || v->y1 > v->stroke + STOP_OVERRUN_M ||
        v->y2 < -STOP_OVERRUN_M || v->y2 > v->stroke + STOP_OVERRUN_M) {
        model_log_error(m, "y1 = %g m, y2 = %g m overran an end stop (stroke 0 .. %g m) by more "
                        "than %g m: k_stop = %g N/m is too soft for the forces",
                        v->y1, v->y2, v->stroke, STOP_OVERRUN_M, v->k_stop);
        return false;
    }
    if (fabs(v->tilt) > v->tilt_stop + 0.01) {
        model_log_error(m, "tilt = %g rad overran the tilt stop %g rad: k_tilt_stop = %g N.m/rad "
                        "is too soft", v->tilt, v->tilt_stop, v->k_tilt_stop);
        return false;
    }
    for (i = 0; i < 5; i++) {
        if (fabs(p[i]) > P_MAX_PA) {
            model_log_error(m, "%s = %g Pa is beyond %g Pa: the model diverged (check the "
                            "parameters and max_substep)", p_names[i], p[i], P_MAX_PA);
            return false;
        }
    }
    return true;
}
