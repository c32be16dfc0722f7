/* One ballscrew feed-drive axis as a two-inertia torsional model, shared by the plants that
 * carry such axes (fmus/ballscrew, fmus/xy_table).
 *
 * Motor inertia J_m and the table and screw reflected to the motor J_L, coupled by the
 * torsional spring k and damper c (docs/physics.md §1, text eqs. 6.88-6.93):
 *   J_m th_m'' = T_m - c(w_m - w_L) - k(th_m - th_L) - B_m w_m - T_c_m tanh(w_m/w_s)
 *   J_L th_L'' = c(w_m - w_L) + k(th_m - th_L) + r_g F_load
 *                - (b_L r_g^2 w_L + F_c_L r_g tanh(w_L/w_s))
 * with r_g = h_p/(2 pi) (m/rad) and the table at x = r_g th_L. The axis's states are
 * x = [th_m, w_m, th_L, w_L]. The Coulomb friction is tanh-smoothed over w_s (rad/s). */
#ifndef TWO_INERTIA_AXIS_H
#define TWO_INERTIA_AXIS_H

#include <math.h>

typedef struct {
    double J_m;   /* motor-side inertia, kg m^2 */
    double J_L;   /* table and screw inertia reflected to the motor, kg m^2 */
    double k;     /* torsional stiffness at the current position, N m/rad */
    double c;     /* damping between the inertias, N m s/rad */
    double r_g;   /* table travel per motor radian, m/rad (h_p/2 pi) */
    double B_m;   /* motor viscous friction to ground, N m s/rad */
    double T_c_m; /* motor Coulomb friction torque, N m */
    double b_L;   /* table viscous friction, N s/m */
    double F_c_L; /* table Coulomb friction force, N */
    double w_s;   /* tanh smoothing velocity of the Coulomb friction, rad/s */
} TwoInertiaAxis;

/* Derivatives dx of the axis's four states x under the motor torque torque_Nm (N m) and the
 * external force F_load_N (N, on the table in +x). */
static inline void two_inertia_derivatives(const TwoInertiaAxis *a, double torque_Nm,
                                           double F_load_N, const double *x, double *dx) {
    /* shaft torque from the spring-damper between the inertias */
    const double t_shaft = a->c * (x[1] - x[3]) + a->k * (x[0] - x[2]);
    /* tanh only when there is Coulomb friction: it dominates the cost of a derivative */
    const double t_fric_m =
        a->B_m * x[1] + (a->T_c_m != 0.0 ? a->T_c_m * tanh(x[1] / a->w_s) : 0.0);
    const double t_fric_l = a->b_L * x[3] * a->r_g * a->r_g +
                            (a->F_c_L != 0.0 ? a->F_c_L * a->r_g * tanh(x[3] / a->w_s) : 0.0);
    dx[0] = x[1];
    dx[1] = (torque_Nm - t_shaft - t_fric_m) / a->J_m;
    dx[2] = x[3];
    dx[3] = (t_shaft + a->r_g * F_load_N - t_fric_l) / a->J_L;
}

/* Largest |h lambda| of the axis for an RK4 sub-step h (s): the Coulomb friction's tanh acts
 * as a viscous term T_c/w_s near zero velocity, so the motor and table friction rates and the
 * torsional mode sqrt(k (1/J_m + 1/J_L)) are each bounded; which one is in *what (0 motor
 * friction, 1 table friction, 2 torsional mode). Fixed-step RK4 is stable for real
 * eigenvalues |h lambda| < 2.785 and for the oscillatory mode |h omega| < 2.8. */
static inline double two_inertia_rk4_hlambda(const TwoInertiaAxis *a, double h, int *what) {
    const double motor = h * (a->B_m + a->T_c_m / a->w_s) / a->J_m;
    const double table = h * (a->b_L * a->r_g * a->r_g + a->F_c_L * a->r_g / a->w_s) / a->J_L;
    const double mode = h * sqrt(a->k * (1.0 / a->J_m + 1.0 / a->J_L));
    *what = 0;
    if (table > motor) *what = 1;
    if (mode > (table > motor ? table : motor)) *what = 2;
    return fmax(motor, fmax(table, mode));
}

#endif /* TWO_INERTIA_AXIS_H */
