/* Drive firmware, one call per drive tick. See drive_firmware.h. The steps:
 * encoder differentiation, optional acceleration feedback, CSP/CSV/CST setpoints,
 * Tustin velocity PI, current loop (gain or Tustin first-order lag), torque limit with
 * conditional anti-windup. Keep the operation order identical to
 * drivers/firmware.py:PythonFirmware.tick (the paths are compared to 1e-9). */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "drive_firmware.h"
/* the generated header: DRIVE_FIRMWARE_LIMITS, the gain rules of fmus/firmware_blocks.toml */
#include "model_variables.h"

void drive_firmware_reset(DriveFirmwareState *s) {
    memset(s, 0, sizeof(*s));
    s->first = true;
    s->mode_prev = FW_MODE_OFF;
}

/* The DriveFirmwareGains field of each variable of the drive_firmware block with a rule; a
 * rule on a variable without one here does not compile. */
#define FW_GAIN_Kp Kp
#define FW_GAIN_Ki Ki
#define FW_GAIN_Ka Ka
#define FW_GAIN_Kt Kt
#define FW_GAIN_torque_limit torque_limit_Nm
#define FW_GAIN_acc_gain acc_gain_s
#define FW_GAIN_current_tau current_tau_s
#define FW_GAIN_Kv_pos Kv_pos
#define FW_GAIN_feedback_scale feedback_scale
#define FW_GAIN_encoder_counts encoder_counts

/* Check one gain against its rule from the generated header (finite, and e.g. "> 0"). */
#define CHECK_GAIN(member)                                                               \
    if (!DRIVE_FIRMWARE_LIMIT_OK_##member(g->FW_GAIN_##member)) {                         \
        snprintf(msg, msg_len, "%s%s = %g %s", prefix, #member,                          \
                 (double)(g->FW_GAIN_##member), DRIVE_FIRMWARE_LIMIT_RULE_##member);     \
        return false;                                                                    \
    }

bool drive_firmware_check_gains(const DriveFirmwareGains *g, const char *prefix, char *msg,
                                size_t msg_len) {
    DRIVE_FIRMWARE_LIMITS(CHECK_GAIN)
    return true;
}

bool drive_firmware_check_command(const DriveFirmwareCommand *c, const char *prefix, char *msg,
                                  size_t msg_len) {
    if (c->mode != FW_MODE_OFF && c->mode != FW_MODE_CSP && c->mode != FW_MODE_CSV &&
        c->mode != FW_MODE_CST) {
        snprintf(msg, msg_len, "%smode = %d is not a firmware mode (0 off, 8 CSP, 9 CSV, "
                 "10 CST)", prefix, c->mode);
        return false;
    }
    if (c->exc_point != FW_EXC_NONE && c->exc_point != FW_EXC_TORQUE &&
        c->exc_point != FW_EXC_VELOCITY) {
        snprintf(msg, msg_len, "%sexc_point = %d is not an excitation point (0 none, "
                 "1 torque, 2 velocity)", prefix, c->exc_point);
        return false;
    }
    return true;
}

double drive_firmware_tick(DriveFirmwareState *s, const DriveFirmwareGains *g,
                           const DriveFirmwareCommand *c, double theta_m_rad, double a_load,
                           double dt_s, int k, int n) {
    double counts, theta_q, v_fb, exc, torque, integrator_new;
    if (c->mode == FW_MODE_OFF) {
        /* 6. power stage off: no torque, integrators and filters cleared */
        drive_firmware_reset(s);
        s->x_prev_target = c->position_target;
        return 0.0;
    }
    /* 1. encoder: quantise to whole increments, backward difference */
    counts = (double)g->encoder_counts;
    theta_q = floor(theta_m_rad * counts / FW_TWO_PI) * FW_TWO_PI / counts;
    if (s->first) {
        s->theta_q_prev = theta_q;
        s->first = false;
    }
    v_fb = g->feedback_scale * (theta_q - s->theta_q_prev) / dt_s;
    s->theta_q_prev = theta_q;
    /* 2. active damping: table acceleration added to the feedback (docs/physics.md §1) */
    if (g->acc_gain_s != 0.0) v_fb += g->acc_gain_s * a_load;
    exc = (k < c->n_exc) ? c->exc[k] : 0.0;
    integrator_new = 0.0;
    if (c->mode == FW_MODE_CST) {
        /* 5. CST: torque straight from the target; the PI and current filter rest */
        s->integrator = 0.0;
        s->e_prev = 0.0;
        s->w_prev = 0.0;
        s->i_prev = 0.0;
        torque = c->torque_target_Nm + c->torque_offset_Nm;
    } else {
        double v_set, e, u, w, i;
        if (c->mode == FW_MODE_CSP) {
            double x_t;
            /* entering CSP: no previous target to interpolate from */
            if (k == 0 && s->mode_prev != FW_MODE_CSP) s->x_prev_target = c->position_target;
            /* 3. linear interpolation of the target across the cycle */
            x_t = s->x_prev_target +
                  (c->position_target - s->x_prev_target) * (double)(k + 1) / (double)n;
            v_set = g->Kv_pos * (x_t - g->feedback_scale * theta_q) + c->velocity_offset;
        } else {
            v_set = c->velocity_target + c->velocity_offset;
        }
        if (c->exc_point == FW_EXC_VELOCITY) v_set += exc;
        /* 4. velocity PI, integral by Tustin (trapezoid) */
        e = v_set - v_fb;
        integrator_new = s->integrator + g->Ki * dt_s / 2.0 * (e + s->e_prev);
        s->e_prev = e;
        u = g->Kp * e + integrator_new;
        /* 5. current loop: gain Ka, or Ka/(tau s + 1) discretised by Tustin */
        w = g->Ka * u;
        if (g->current_tau_s > 0.0) {
            const double den = 2.0 * g->current_tau_s + dt_s;
            i = (2.0 * g->current_tau_s - dt_s) / den * s->i_prev + dt_s / den * (w + s->w_prev);
        } else {
            i = w;
        }
        s->w_prev = w;
        s->i_prev = i;
        torque = g->Kt * i + c->torque_offset_Nm;
    }
    if (c->exc_point == FW_EXC_TORQUE) torque += exc;
    /* torque limit; conditional anti-windup: a clipped tick keeps the old integral */
    s->limited = false;
    if (torque > g->torque_limit_Nm) {
        torque = g->torque_limit_Nm;
        s->limited = true;
    } else if (torque < -g->torque_limit_Nm) {
        torque = -g->torque_limit_Nm;
        s->limited = true;
    }
    if (!s->limited && c->mode != FW_MODE_CST) s->integrator = integrator_new;
    s->mode_prev = c->mode;
    if (k == n - 1) s->x_prev_target = c->position_target;
    return torque;
}
