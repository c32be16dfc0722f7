/* Hydraulic axis firmware of the press brake: one controller per cylinder, run
 * at every drive tick inside the press-brake FMU and commanded once per bus cycle (the fast
 * path of docs/architecture.md "Speed", like fmus/common/drive_firmware.c for the servo
 * drives).
 * FMI variables carry the prefixes hy1_ / hy2_. drivers/hydraulic_firmware.py is the same
 * algorithm, operation for operation; the two agree to rounding
 * (tests/test_hydraulic_firmware.py). The control law and why it was chosen are in
 * hydraulic_axis.c. */
#ifndef HYDRAULIC_AXIS_H
#define HYDRAULIC_AXIS_H

#include <stdbool.h>
#include <stddef.h>

#define HY_MODE_OFF 0      /* valve 0, states cleared */
#define HY_MODE_POSITION 1 /* CSP-like position control with the pressure limit */
#define HY_MODE_PRESS 2    /* position control plus the force limit */

typedef struct {
    double Kv;          /* position loop gain, 1/s */
    double Ki;          /* position integral gain, 1/s^2 */
    double K_valve;     /* valve flow gain per edge, m^3/(s Pa^0.5), for the flow linearisation */
    double p_supply_Pa; /* nominal supply pressure of the flow linearisation, Pa */
    double dp_min_Pa;   /* floor of the metering drop in the linearisation, Pa */
    double K_dpf_per_N; /* dynamic force (pressure) feedback gain, valve per N */
    double tau_dpf_s;   /* high-pass time constant of the force feedback, s */
    double e_band_m;    /* integral runs only while |e| <= e_band, m */
    double K_pl_per_Pa; /* pressure/force limit override gain, valve per Pa */
    double p_limit_Pa;  /* cap-side pressure limit, Pa */
    double A_A_m2;      /* cap-side piston area, m^2 */
    double A_B_m2;      /* rod-side piston area, m^2 */
} HydraulicAxisGains;

typedef struct {
    int mode;                 /* HY_MODE_* */
    double position_target_m; /* target at the end of the cycle, m (down) */
    double force_limit_N;     /* force limit in HY_MODE_PRESS, N (+ down) */
} HydraulicAxisCommand;

typedef struct {
    bool first;              /* true until the first active tick after OFF */
    double integral_m_s;     /* integral of the position error, m s */
    double force_lp_N;       /* low-passed cylinder force (the high-pass is F - F_lp), N */
    double x_prev_target_m;  /* target of the previous cycle (interpolation), m */
    bool limited;            /* the pressure/force limit clipped the valve this tick */
    double position_error_m; /* e of the last tick, m */
    double force_N;          /* cylinder force pA A_A - pB A_B of the last tick, N */
    double valve;            /* valve command of the last tick, normalised */
} HydraulicAxisState;

/* Power-on state: OFF, integral and filters cleared. */
void hydraulic_axis_reset(HydraulicAxisState *s);

/* Check gains (against the rules of the hydraulic_axis block, fmus/firmware_blocks.toml,
 * through the generated model_variables.h; the piston areas > 0) / command; on a bad value
 * write a message naming prefix+name into msg and return false. */
bool hydraulic_axis_check_gains(const HydraulicAxisGains *g, const char *prefix, char *msg,
                                size_t msg_len);
bool hydraulic_axis_check_command(const HydraulicAxisCommand *c, const char *prefix, char *msg,
                                  size_t msg_len);

/* One drive tick k (0-based) of a cycle of n ticks: returns the valve command (+-1) to hold
 * over the tick, from the encoder position y_enc_m and the chamber pressures at the tick
 * start; dt_s is the tick. */
double hydraulic_axis_tick(HydraulicAxisState *s, const HydraulicAxisGains *g,
                           const HydraulicAxisCommand *c, double y_enc_m, double pA_Pa,
                           double pB_Pa, double dt_s, int k, int n);

#endif /* HYDRAULIC_AXIS_H */
