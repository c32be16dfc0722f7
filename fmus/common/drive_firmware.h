/* Drive firmware: the per-tick current and velocity loops of a virtual servo drive.
 *
 * This is the "fast path" of docs/architecture.md "Speed": it runs once per drive tick inside the
 * plant FMU, so Python crosses into C once per bus cycle. It is a plain struct and
 * function so a plant with several motors embeds one DriveFirmwareState per drive (its FMI
 * variables carry a name prefix such as fw1_ / fw2_). drivers/firmware.py:PythonFirmware
 * is the same algorithm, operation for operation, for FMUs without it; the two must agree
 * to rounding (tests/test_firmware_paths.py). */
#ifndef DRIVE_FIRMWARE_H
#define DRIVE_FIRMWARE_H

#include <stdbool.h>
#include <stddef.h>

/* Operating modes: the active ones carry their CiA 402 0x6060 values. */
#define FW_MODE_OFF 0
#define FW_MODE_CSP 8   /* cyclic synchronous position */
#define FW_MODE_CSV 9   /* cyclic synchronous velocity */
#define FW_MODE_CST 10  /* cyclic synchronous torque */

/* Where the measuring function adds its excitation (drivers.firmware_api.ExcitationPoint) */
#define FW_EXC_NONE 0
#define FW_EXC_TORQUE 1    /* added to the torque command, N m */
#define FW_EXC_VELOCITY 2  /* added to the velocity setpoint, velocity unit */

/* 2 pi as the same double literal the Python twin uses. */
#define FW_TWO_PI 6.283185307179586

typedef struct {
    double Kp;              /* velocity PI proportional gain, V per velocity unit */
    double Ki;              /* velocity PI integral gain, V per (velocity unit s) */
    double Ka;              /* current amplifier gain, A/V */
    double Kt;              /* torque constant, N m/A */
    double torque_limit_Nm; /* symmetric torque limit, N m */
    double acc_gain_s;      /* acceleration feedback gain, s (1/omega0 for active damping) */
    double current_tau_s;   /* first-order current loop time constant, s; 0: pure gain */
    double Kv_pos;          /* CSP position loop gain, 1/s */
    double feedback_scale;  /* velocity unit per motor rad/s */
    int encoder_counts;     /* motor encoder increments per revolution */
} DriveFirmwareGains;

/* The gains of one firmware instance from a plant's generated ModelVariables, whose
 * variables carry the instance's prefix (fw_, fw1_, ...): DRIVE_FIRMWARE_GAINS(v, fw1_). */
#define DRIVE_FIRMWARE_GAINS(v, p)                                                    \
    ((DriveFirmwareGains){(v)->p##Kp, (v)->p##Ki, (v)->p##Ka, (v)->p##Kt,             \
                          (v)->p##torque_limit, (v)->p##acc_gain, (v)->p##current_tau, \
                          (v)->p##Kv_pos, (v)->p##feedback_scale, (v)->p##encoder_counts})

typedef struct {
    int mode;                 /* FW_MODE_* */
    double position_target;   /* velocity unit s (m for a ballscrew) */
    double velocity_target;   /* velocity unit */
    double torque_target_Nm;
    double velocity_offset;   /* velocity unit */
    double torque_offset_Nm;
    int exc_point;            /* FW_EXC_* */
    const double *exc;        /* excitation samples of this cycle, one per tick */
    int n_exc;                /* length of exc */
} DriveFirmwareCommand;

typedef struct {
    bool first;             /* true until the first active tick after OFF */
    int mode_prev;          /* mode of the previous tick */
    double theta_q_prev;    /* quantised motor angle of the previous tick, rad */
    double integrator;      /* velocity PI integral state, V */
    double e_prev;          /* velocity error of the previous tick */
    double w_prev;          /* current loop input (Ka u) of the previous tick, A */
    double i_prev;          /* current loop output of the previous tick, A */
    double x_prev_target;   /* position target of the previous cycle (CSP interpolation) */
    bool limited;           /* the torque limit clipped during the last tick */
} DriveFirmwareState;

/* Power-on state: OFF, integrators cleared. */
void drive_firmware_reset(DriveFirmwareState *s);

/* Check the gains against the rules of the drive_firmware block (fmus/firmware_blocks.toml,
 * through the generated model_variables.h); on a bad value write a message naming
 * prefix+gain into msg and return false. */
bool drive_firmware_check_gains(const DriveFirmwareGains *g, const char *prefix, char *msg,
                                size_t msg_len);

/* Check the command's mode and excitation point (same message convention). */
bool drive_firmware_check_command(const DriveFirmwareCommand *c, const char *prefix, char *msg,
                                  size_t msg_len);

/* One drive tick k (0-based) of a cycle of n ticks; returns the motor torque (N m) to hold
 * over the tick. theta_m_rad is the motor angle and a_load the load acceleration (velocity
 * unit/s) at the start of the tick; dt_s is the tick. */
double drive_firmware_tick(DriveFirmwareState *s, const DriveFirmwareGains *g,
                           const DriveFirmwareCommand *c, double theta_m_rad, double a_load,
                           double dt_s, int k, int n);

#endif /* DRIVE_FIRMWARE_H */
