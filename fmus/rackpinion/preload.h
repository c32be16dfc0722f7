/* Torque-equalisation (preload) controller of a master-slave double-pinion drive.
 *
 * docs/physics.md §2, corrected structure of the paper's Fig. 1 (eqs. 7-14 with the errata):
 *     e_Q = M_T - (K_TM tau1 - K_TS tau2),   u = Q e_Q,   Q = Kp (1 + 1/(Ti s))
 * and u is added to the master's speed setpoint and subtracted from the slave's, so the
 * static torques settle at tau1 = +M_T, tau2 = -M_T (no net axis force).
 *
 * The torques of this tick depend on u through the velocity PIs (their proportional and
 * Tustin feedthrough), and u depends on the torques: an algebraic loop. It is solved
 * exactly per tick: the caller probes each firmware for tau_i = a_i + b_i * offset_i (see
 * model.c), so the implemented map equals the corrected transfer functions with M(z),
 * S(z), Q(z) Tustin-discretised at the tick, with no extra delay.
 * drivers/preload.py:PreloadController is the same algorithm, operation for operation. */
#ifndef PRELOAD_H
#define PRELOAD_H

#include <stdbool.h>
#include <stddef.h>

typedef struct {
    double Kp;   /* proportional gain, (rad/s)/N m */
    double Ti_s; /* integral time, s (> 0) */
    double K_TM; /* torque weighting factor of the master */
    double K_TS; /* torque weighting factor of the slave */
} PreloadGains;

typedef struct {
    double integrator; /* Tustin integral state, rad/s */
    double e_prev;     /* torque error of the previous tick, N m */
    double u;          /* output of the last tick, rad/s */
    double e;          /* torque error of the last tick, N m */
} PreloadState;

/* Cleared state (u = 0). */
void preload_reset(PreloadState *s);

/* Check the gains; on a bad value write a message naming prefix+gain and return false. */
bool preload_check_gains(const PreloadGains *g, const char *prefix, char *msg, size_t msg_len);

/* Solve this tick's loop for u (rad/s) given tension torque M_T (N m) and the firmware
 * maps tau1 = a1 + b1 u, tau2 = a2 - b2 u. Stores u and the error e in *s; the integral
 * is updated by preload_commit. */
double preload_solve(PreloadState *s, const PreloadGains *g, double M_T_Nm, double a1,
                     double b1, double a2, double b2, double dt_s);

/* Advance the integral with this tick's error (Tustin); a tick on which a torque limit
 * clipped keeps the old integral (conditional anti-windup, as the firmware does). */
void preload_commit(PreloadState *s, const PreloadGains *g, bool frozen, double dt_s);

#endif /* PRELOAD_H */
