/* Hydraulic axis firmware (see hydraulic_axis.h; twin: drivers/hydraulic_firmware.py).
 *
 * Per tick k of a cycle of n ticks (dt = tick):
 *  1. reference (CSP-like): x_ref = x_prev + (x_t - x_prev)(k + 1)/n, velocity feed-forward
 *     v_ff = (x_t - x_prev)/(n dt); x_prev := x_t on the first active tick after OFF.
 *  2. position PI on the 0.005 mm encoder: e = x_ref - y_enc, v_cmd = v_ff + Kv e + Ki I.
 *     The encoder is not differentiated (one count per tick is 40 mm/s at 8 kHz).
 *  3. meter-in flow linearisation (docs/physics.md §3 orifice law Q = K u sqrt(dp)): down
 *     u = v_cmd A_A/(K sqrt(p_s - pA)), up u = v_cmd A_B/(K sqrt(p_s - pB)), dp floored at
 *     dp_min, so the velocity loop gain stays Kv whatever the load pressure;
 *     minus the dynamic force feedback K_dpf (F - F_lp), F = pA A_A - pB A_B,
 *     F_lp' = (F - F_lp)/tau_dpf (forward Euler).
 *  4. limit override (min-select): u <= K_pl (p_limit - pA), and in PRESS mode also
 *     u <= (K_pl/A_A)(F_limit - F); then u is clipped to +-1.
 *  5. anti-windup: the integral advances only while no limit/saturation holds u back in
 *     the direction e pushes, and only while |e| <= e_band.
 *
 * Why: leakage and viscous friction alone damp the ~83 Hz hydraulic mode with zeta_h ~
 * 0.007 (docs/physics.md §3), which limits a plain P loop to Kv < 2 zeta_h w_h ~ 9 1/s, and a P
 * loop leaves a load error (tests: a 20 kN step at mid-stroke leaves ~0.1 mm with Kv = 8).
 * So position PI (defaults Kv = 30 1/s, Ki = 300 1/s^2):
 *  - the integral removes the load error (the 20 kN step is back within 0.3 um; bending
 *    depth within 2 um);
 *  - the meter-in flow linearisation keeps the loop gain Kv from no load to the ~100 bar
 *    of the bend (sqrt(p_s - pA) falls by ~25 %), so the ram follows the pressing ramp;
 *  - the high-passed force (pressure) feedback adds damping to the hydraulic mode like a
 *    leakage orifice, but without its static stiffness loss. Measured, its effect in this
 *    plant is modest (first-cycle pressure ripple after a 20 kN step 2.9 vs 3.3 bar without
 *    it): the open valve's flow-pressure coefficient and the counterbalance valves already
 *    damp the mode in motion, and Kv = 30 is stable without it too; it is kept as the
 *    margin for stiffer/less damped parameter sets (K_dpf = 0 switches it off);
 *  - the error band keeps the integral from charging during the transient lag while the
 *    oil column (beta A_A^2/V_A ~ 1.5e8 N/m) takes up the bending force; with a hard
 *    0.5 m/s^2 stop of the pressing ramp it cuts the Y1 overshoot from 31 to 4 um;
 *  - the min-select override is the pressure limit: it only ever closes the valve towards
 *    the cap side, so pA cannot exceed p_limit beyond the override's proportional droop
 *    (measured: 94.9 bar with a 95 bar limit). It cannot lower the cap pressure while the
 *    cap side is the meter-out side (braking an upward move: ~90 bar near the top). */
#include "hydraulic_axis.h"

#include <math.h>
#include <stdio.h>

/* the generated header: HYDRAULIC_AXIS_LIMITS, the gain rules of fmus/firmware_blocks.toml */
#include "model_variables.h"

void hydraulic_axis_reset(HydraulicAxisState *s) {
    s->first = true;
    s->integral_m_s = 0.0;
    s->force_lp_N = 0.0;
    s->x_prev_target_m = 0.0;
    s->limited = false;
    s->position_error_m = 0.0;
    s->force_N = 0.0;
    s->valve = 0.0;
}

static bool bad(double value, bool strictly_positive) {
    return !isfinite(value) || value < 0.0 || (strictly_positive && value == 0.0);
}

/* The HydraulicAxisGains field of each variable of the hydraulic_axis block with a rule; a
 * rule on a variable without one here does not compile. */
#define HY_GAIN_Kv Kv
#define HY_GAIN_Ki Ki
#define HY_GAIN_K_valve K_valve
#define HY_GAIN_p_supply_nom p_supply_Pa
#define HY_GAIN_dp_min dp_min_Pa
#define HY_GAIN_K_dpf K_dpf_per_N
#define HY_GAIN_tau_dpf tau_dpf_s
#define HY_GAIN_e_band e_band_m
#define HY_GAIN_K_pl K_pl_per_Pa
#define HY_GAIN_p_limit p_limit_Pa

/* Check one gain against its rule from the generated header (finite, and e.g. "> 0"). */
#define CHECK_GAIN(member)                                                               \
    if (!HYDRAULIC_AXIS_LIMIT_OK_##member(g->HY_GAIN_##member)) {                         \
        snprintf(msg, msg_len, "%s%s = %g %s", prefix, #member,                          \
                 (double)(g->HY_GAIN_##member), HYDRAULIC_AXIS_LIMIT_RULE_##member);     \
        return false;                                                                    \
    }

bool hydraulic_axis_check_gains(const HydraulicAxisGains *g, const char *prefix, char *msg,
                                size_t msg_len) {
    /* the piston areas come from the plant's geometry, not from the block */
    const char *names[2] = {"A_A", "A_B"};
    const double areas[2] = {g->A_A_m2, g->A_B_m2};
    int i;
    HYDRAULIC_AXIS_LIMITS(CHECK_GAIN)
    for (i = 0; i < 2; i++) {
        if (bad(areas[i], true)) {
            snprintf(msg, msg_len, "%s%s = %g must be > 0", prefix, names[i], areas[i]);
            return false;
        }
    }
    return true;
}

bool hydraulic_axis_check_command(const HydraulicAxisCommand *c, const char *prefix, char *msg,
                                  size_t msg_len) {
    if (c->mode != HY_MODE_OFF && c->mode != HY_MODE_POSITION && c->mode != HY_MODE_PRESS) {
        snprintf(msg, msg_len, "%smode = %d is not 0 (off), 1 (position) or 2 (press)", prefix,
                 c->mode);
        return false;
    }
    return true;
}

double hydraulic_axis_tick(HydraulicAxisState *s, const HydraulicAxisGains *g,
                           const HydraulicAxisCommand *c, double y_enc_m, double pA_Pa,
                           double pB_Pa, double dt_s, int k, int n) {
    const double force = pA_Pa * g->A_A_m2 - pB_Pa * g->A_B_m2;
    double x_t, x_p, x_ref, v_ff, e, v_cmd, dp, area, u_pos, u_max, u;
    bool clipped_up, clipped_down;
    s->force_N = force;
    s->limited = false;
    if (c->mode == HY_MODE_OFF) {
        hydraulic_axis_reset(s);
        s->force_N = force;
        return 0.0;
    }
    if (s->first) {
        s->first = false;
        s->x_prev_target_m = c->position_target_m;
        s->force_lp_N = force;
        s->integral_m_s = 0.0;
    }
    x_t = c->position_target_m;
    x_p = s->x_prev_target_m;
    x_ref = x_p + (x_t - x_p) * (double)(k + 1) / (double)n;
    v_ff = (x_t - x_p) / ((double)n * dt_s);
    e = x_ref - y_enc_m;
    v_cmd = v_ff + g->Kv * e + g->Ki * s->integral_m_s;
    if (v_cmd >= 0.0) {
        dp = g->p_supply_Pa - pA_Pa;
        area = g->A_A_m2;
    } else {
        dp = g->p_supply_Pa - pB_Pa;
        area = g->A_B_m2;
    }
    if (dp < g->dp_min_Pa) dp = g->dp_min_Pa;
    u_pos = v_cmd * area / (g->K_valve * sqrt(dp));
    u_pos = u_pos - g->K_dpf_per_N * (force - s->force_lp_N);
    s->force_lp_N = s->force_lp_N + (force - s->force_lp_N) * (dt_s / g->tau_dpf_s);
    u_max = g->K_pl_per_Pa * (g->p_limit_Pa - pA_Pa);
    if (c->mode == HY_MODE_PRESS) {
        const double u_max_f = (g->K_pl_per_Pa / g->A_A_m2) * (c->force_limit_N - force);
        if (u_max_f < u_max) u_max = u_max_f;
    }
    u = u_pos;
    if (u > u_max) {
        u = u_max;
        s->limited = true;
    }
    clipped_up = u > 1.0;
    clipped_down = u < -1.0;
    if (clipped_up) {
        u = 1.0;
    } else if (clipped_down) {
        u = -1.0;
    }
    if (!((s->limited || clipped_up) && e > 0.0) && !(clipped_down && e < 0.0) &&
        -g->e_band_m <= e && e <= g->e_band_m) {
        s->integral_m_s = s->integral_m_s + e * dt_s;
    }
    if (k == n - 1) s->x_prev_target_m = x_t;
    s->position_error_m = e;
    s->valve = u;
    return u;
}
