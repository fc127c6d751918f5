/*
 * A plain C simulation loop that embeds the controller treegen exports as C99 source.
 *
 * The plant is a hand-written cart-pole with the same physics as MuJoCo's InvertedPendulum-v5
 * (gymnasium's inverted_pendulum.xml as MuJoCo compiles it): cart and pole masses and the pole's
 * inertia from the model, joint damping 1, motor gear 100, RK4 with a 0.02 s step, two steps per
 * 0.04 s control period. One step agrees with MuJoCo's to about 1e-16. The slider's joint limit
 * (|x| = 1 m) is not modelled, so the states agree only while |x| < 1.
 *
 * Build (see README.md):  cc -std=c99 -O2 -I GEN cartpole_sim.c GEN/treegen_controller.c -lm
 * Run:                    ./cartpole_sim [steps [x theta x_dot theta_dot]]
 * Prints one CSV row per control step (the state the controller saw and the force it chose) to
 * stdout and a one-line summary to stderr; exits 0 if the pole stayed up for every step, 1 if it fell.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#ifndef CONTROLLER_HEADER
#define CONTROLLER_HEADER "treegen_controller.h"
#endif
#include CONTROLLER_HEADER
#ifndef CONTROLLER_ACT
#define CONTROLLER_ACT treegen_controller_act
#endif

/* InvertedPendulum-v5's compiled model (mujoco: body_mass, body_inertia, body_ipos, dof_damping, gear) */
static const double CART_MASS = 10.47197551196598;   /* kg: capsule r 0.1, half-length 0.1, density 1000 */
static const double POLE_MASS = 5.018591641363306;   /* kg: capsule r 0.049 from (0,0,0) to (0.001,0,0.6) */
static const double POLE_INERTIA = 0.1887497668730885; /* kg m^2 about the hinge axis, through the centre of mass */
static const double POLE_COM_X = 0.0005;             /* m: centre of mass in the pole's frame */
static const double POLE_COM_Z = 0.3;
static const double DAMPING = 1.0;                   /* N s/m on the slider, N m s/rad on the hinge */
static const double GEAR = 100.0;                    /* N per unit of control */
static const double GRAVITY = 9.81;
static const double TIMESTEP = 0.02;                 /* s: the model's RK4 step */
static const int FRAME_SKIP = 2;                     /* physics steps per control period */
static const double FORCE_LIMIT = 3.0;               /* the actuator's ctrlrange */
static const double THETA_LIMIT = 0.2;               /* rad: the episode fails beyond it */

enum { X, THETA, X_DOT, THETA_DOT, N_STATE };

/* d(state)/dt for state s under control u: the cart-pole's Lagrange equations, solved for the accelerations. */
static void derivative(const double s[N_STATE], double u, double ds[N_STATE])
{
    double c = cos(s[THETA]), sn = sin(s[THETA]);
    double com_x = POLE_COM_X * c + POLE_COM_Z * sn;  /* the pole's centre of mass relative to the hinge */
    double com_z = -POLE_COM_X * sn + POLE_COM_Z * c;
    double m11 = CART_MASS + POLE_MASS;
    double m12 = POLE_MASS * com_z;
    double m22 = POLE_INERTIA + POLE_MASS * (POLE_COM_X * POLE_COM_X + POLE_COM_Z * POLE_COM_Z);
    double f1 = GEAR * u - DAMPING * s[X_DOT] + POLE_MASS * com_x * s[THETA_DOT] * s[THETA_DOT];
    double f2 = -DAMPING * s[THETA_DOT] + POLE_MASS * GRAVITY * com_x;
    double det = m11 * m22 - m12 * m12;
    ds[X] = s[X_DOT];
    ds[THETA] = s[THETA_DOT];
    ds[X_DOT] = (m22 * f1 - m12 * f2) / det;
    ds[THETA_DOT] = (m11 * f2 - m12 * f1) / det;
}

/* One classical Runge-Kutta step of length h, as MuJoCo's RK4 integrator takes it. */
static void rk4_step(double s[N_STATE], double u, double h)
{
    double k1[N_STATE], k2[N_STATE], k3[N_STATE], k4[N_STATE], tmp[N_STATE];
    int i;
    derivative(s, u, k1);
    for (i = 0; i < N_STATE; i++) tmp[i] = s[i] + 0.5 * h * k1[i];
    derivative(tmp, u, k2);
    for (i = 0; i < N_STATE; i++) tmp[i] = s[i] + 0.5 * h * k2[i];
    derivative(tmp, u, k3);
    for (i = 0; i < N_STATE; i++) tmp[i] = s[i] + h * k3[i];
    derivative(tmp, u, k4);
    for (i = 0; i < N_STATE; i++) s[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
}

static double parse(const char *text, const char *what)
{
    char *end;
    double v = strtod(text, &end);
    if (end == text || *end != '\0') {
        fprintf(stderr, "cartpole_sim: %s %s is not a number\n", what, text);
        exit(2);
    }
    return v;
}

int main(int argc, char **argv)
{
    double s[N_STATE] = {0.0, 0.05, 0.0, 0.0};  /* default start: the pole leaning 0.05 rad toward +x */
    long steps = 1000, t;
    double max_theta = 0.0, max_x = 0.0;
    int i, fell = 0;

    if (argc != 1 && argc != 2 && argc != 2 + N_STATE) {
        fprintf(stderr, "usage: %s [steps [x theta x_dot theta_dot]]\n", argv[0]);
        return 2;
    }
    if (argc >= 2) steps = (long)parse(argv[1], "steps");
    for (i = 0; i + 2 < argc; i++) s[i] = parse(argv[i + 2], "state value");
    max_theta = fabs(s[THETA]);
    max_x = fabs(s[X]);

    printf("step,time,x,theta,x_dot,theta_dot,force\n");
    for (t = 0; t < steps; t++) {
        double u = CONTROLLER_ACT(s);  /* the tree: one call, no allocation, no state */
        double applied = u > FORCE_LIMIT ? FORCE_LIMIT : (u < -FORCE_LIMIT ? -FORCE_LIMIT : u);
        printf("%ld,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g\n", t, t * TIMESTEP * FRAME_SKIP, s[X], s[THETA],
               s[X_DOT], s[THETA_DOT], u);
        for (i = 0; i < FRAME_SKIP; i++) rk4_step(s, applied, TIMESTEP);
        if (fabs(s[THETA]) > max_theta) max_theta = fabs(s[THETA]);
        if (fabs(s[X]) > max_x) max_x = fabs(s[X]);
        if (!(fabs(s[THETA]) <= THETA_LIMIT)) {  /* also catches NaN */
            fell = 1;
            t++;
            break;
        }
    }
    fprintf(stderr, "%s after %ld of %ld steps: max |theta| %.4g rad, max |x| %.4g m, "
            "final state %.6g %.6g %.6g %.6g\n", fell ? "fell" : "balanced", t, steps, max_theta, max_x,
            s[X], s[THETA], s[X_DOT], s[THETA_DOT]);
    return fell ? 1 : 0;
}
