/* Piezo plant (paper section 5.1, components/plant.py PiezoPlant):
 * u -> clip to +-u_max -> u_eff = u_sat - h (Bouc-Wen) -> P_n(s) (eq. plantnominal,
 * ZOH-exact per step) -> y = C x + sensor noise. Same operations as the Python core. */
#include <math.h>
#include <stdint.h>

#include "bouc_wen.h"
#include "checks.h"
#include "expm.h"
#include "noise.h"

struct ModelState {
    double A[4][4], B[4], C[4];      /* scipy.signal.tf2ss's companion form of P_n */
    double u_max, noise_std, sensor_gain;
    int hysteresis;
    uint64_t seed;
    BoucWen bw;
    double x[4];
    double dt;                       /* step length of ad_bd (0: none yet) */
    double ad_bd[20];                /* [Ad | Bd] rows, expm([[A, B], [0, 0]] dt) */
};
const size_t model_state_size = sizeof(struct ModelState);

/* Routh-Hurwitz for s^4 + c1 s^3 + c2 s^2 + c3 s + c4: all poles in the open left
 * half-plane (Python: max real part of numpy.roots < 0). */
static int hurwitz(const double c[5]) {
    double c1 = c[1], c2 = c[2], c3 = c[3], c4 = c[4];
    double d2 = c1 * c2 - c3;
    return c1 > 0.0 && c2 > 0.0 && c3 > 0.0 && c4 > 0.0 && d2 > 0.0 && d2 * c3 - c1 * c1 * c4 > 0.0;
}

static void propagator(ModelState *m, double dt) {
    double M[25], E[25];
    for (int i = 0; i < 4; i++) {
        for (int j = 0; j < 4; j++) M[5 * i + j] = m->A[i][j] * dt;
        M[5 * i + 4] = m->B[i] * dt;
    }
    for (int j = 0; j < 5; j++) M[20 + j] = 0.0;
    expm(5, M, E);
    for (int i = 0; i < 20; i++) m->ad_bd[i] = E[i];
    m->dt = dt;
}

int model_setup(Instance *inst) {
    ModelState *m = state_of(inst);
    const double *v = vars(inst);
    static const struct { int vr; const char *name; } NOMINAL[] = {
        {VR_Pn_K, "Pn_K"}, {VR_Pn_z1, "Pn_z1"}, {VR_Pn_z0, "Pn_z0"}, {VR_Pn_a1, "Pn_a1"},
        {VR_Pn_a0, "Pn_a0"}, {VR_Pn_b1, "Pn_b1"}, {VR_Pn_b0, "Pn_b0"}};
    double alpha = v[VR_bw_alpha], beta = v[VR_bw_beta], gamma = v[VR_bw_gamma];
    double asymmetry = v[VR_asymmetry];
    if (!check_positive(inst, "u_max", v[VR_u_max]) || !check_positive(inst, "bw_alpha", alpha) ||
        !check_positive(inst, "bw_beta", beta) ||
        !check_in_range(inst, "bw_gamma", gamma, -beta, beta) ||
        !check_greater(inst, "bw_gamma", gamma, "-bw_beta", -beta) ||
        !check_finite(inst, "asymmetry", asymmetry))
        return 0;
    if (fabs(asymmetry) >= 1.0) return refuse(inst, "asymmetry = %g must be in (-1, 1)", asymmetry);
    if (!check_non_negative(inst, "noise_std", v[VR_noise_std])) return 0;
    if (v[VR_seed] < 0.0) return refuse(inst, "seed = %.0f must be an integer >= 0", v[VR_seed]);
    for (size_t i = 0; i < sizeof NOMINAL / sizeof NOMINAL[0]; i++)
        if (!check_finite(inst, NOMINAL[i].name, v[NOMINAL[i].vr])) return 0;
    /* components/plant.py nominal_tf, then companion_ss (= scipy.signal.tf2ss) */
    double K = v[VR_Pn_K], z1 = v[VR_Pn_z1], z0 = v[VR_Pn_z0];
    double a1 = v[VR_Pn_a1], a0 = v[VR_Pn_a0], b1 = v[VR_Pn_b1], b0 = v[VR_Pn_b0];
    double num[5] = {0.0, 0.0, K, K * z1, K * z0};
    double den[5] = {1.0, a1 + b1, (b0 + a1 * b1) + a0, a1 * b0 + a0 * b1, a0 * b0};
    if (!hurwitz(den))
        return refuse(inst, "P_n poles are not all in the left half-plane (Routh-Hurwitz test on "
                      "s^4 + %g s^3 + %g s^2 + %g s + %g)", den[1], den[2], den[3], den[4]);
    if (!check_positive(inst, "sensor_gain", v[VR_sensor_gain])) return 0;
    int lead = 2;                     /* leading zeros of num are dropped, as companion_ss does */
    while (lead < 5 && num[lead] == 0.0) num[lead++] = 0.0;
    for (int i = 0; i < 4; i++) {
        for (int j = 0; j < 4; j++) m->A[i][j] = i == 0 ? -den[j + 1] : (j == i - 1 ? 1.0 : 0.0);
        m->B[i] = i == 0 ? 1.0 : 0.0;
        m->C[i] = num[i + 1] - num[0] * den[i + 1];
    }
    m->u_max = v[VR_u_max];
    m->hysteresis = v[VR_hysteresis] != 0.0;
    m->noise_std = v[VR_noise_std];
    m->seed = (uint64_t)v[VR_seed];
    m->sensor_gain = v[VR_sensor_gain];
    m->bw.a_up = alpha * (1.0 + asymmetry);
    m->bw.a_down = alpha * (1.0 - asymmetry);
    m->bw.beta = beta;
    m->bw.gamma = gamma;
    m->bw.h = m->bw.u_last = 0.0;
    for (int i = 0; i < 4; i++) m->x[i] = 0.0;
    propagator(m, MODEL_DEFAULT_STEP);     /* the usual step, ready before the first doStep */
    return 1;
}

/* u saturated at +-u_max: Python's min(max(u, -u_max), u_max). */
static double saturate(const ModelState *m, double u) {
    double v = -m->u_max > u ? -m->u_max : u;
    return m->u_max < v ? m->u_max : v;
}

void model_outputs(Instance *inst) {
    const ModelState *m = state_of(inst);
    double *v = vars(inst);
    double u = saturate(m, v[VR_u]);
    const double *c = m->C, *x = m->x;
    double s = c[0] * x[0] + c[1] * x[1] + c[2] * x[2] + c[3] * x[3];
    double noise = 0.0;
    if (m->noise_std != 0.0) noise = m->noise_std * standard_normal(m->seed, (uint64_t)steps_taken(inst));
    v[VR_y] = s + noise;
    v[VR_displacement] = s / m->sensor_gain;
    v[VR_h] = m->hysteresis ? bouc_wen_peek(&m->bw, u) : 0.0;
}

/* Commit the jump to u(k) and hold u_eff = u_sat - h over dt (PiezoPlant.step). */
int model_step(Instance *inst, long long n, double dt) {
    ModelState *m = state_of(inst);
    (void)n;
    dt = snapped_step(dt);                    /* steps a master rounded differently share one propagator */
    if (dt != m->dt) propagator(m, dt);       /* no allocation: fixed-size work arrays */
    const double *a = m->ad_bd;
    double u = saturate(m, vars(inst)[VR_u]);
    if (m->hysteresis) u -= bouc_wen_commit(&m->bw, u);
    double x0 = m->x[0], x1 = m->x[1], x2 = m->x[2], x3 = m->x[3];
    m->x[0] = a[0] * x0 + a[1] * x1 + a[2] * x2 + a[3] * x3 + a[4] * u;
    m->x[1] = a[5] * x0 + a[6] * x1 + a[7] * x2 + a[8] * x3 + a[9] * u;
    m->x[2] = a[10] * x0 + a[11] * x1 + a[12] * x2 + a[13] * x3 + a[14] * u;
    m->x[3] = a[15] * x0 + a[16] * x1 + a[17] * x2 + a[18] * x3 + a[19] * u;
    return 1;
}
