/* Piezo plant (paper section 5.1, components/model/plant.py PiezoPlant):
 * u -> clip to +-u_max -> slew limit -> amplifier pole (optional) -> v ->
 * u_eff = v - h (Bouc-Wen of v(t_k)) -> (1 + gain_error) P_n(s) M(s) (eq. plantnominal and
 * the optional extra mode, ZOH-exact per step) -> y = C x + sensor noise.
 * Same operations as the Python core, in the same order. */
#include "portable.h"

#include <math.h>
#include <stdint.h>
#include <string.h>

#include "bouc_wen.h"
#include "checks.h"
#include "expm.h"
#include "noise.h"
#include "sampler.h"

#define PI 3.141592653589793 /* Python's math.pi */
#define STATES_MAX 7         /* P_n 4, the extra mode 2, the amplifier pole 1 */
#define INPUTS_MAX 2         /* u_eff; or u_c and -h with the pole */
#define ROWS_MAX (STATES_MAX * (STATES_MAX + INPUTS_MAX))
#define HALVINGS_MAX 16 /* model exchange: [Phi | Gamma] of Ts / 2^j, j < HALVINGS_MAX */
#define TAYLOR_TERMS 5  /* ... and of the remainder r, |M r| < 2^-9: the 6th term below 2e-19 */
#define POLY_MAX 26     /* y(t_k + tau) as a polynomial in tau - Ts/2: at most 26 Taylor terms */

struct ModelState {
    double A[STATES_MAX][STATES_MAX]; /* components/model/plant.py augmented() */
    double B[INPUTS_MAX][STATES_MAX]; /* input columns */
    double C[4];                      /* (1 + gain_error) C_P on x_P */
    int n, inputs, pole;              /* states, input columns, amplifier pole on */
    double u_max, noise_std, sensor_gain, slew_rate;
    int hysteresis;
    uint64_t seed;
    /* a cache, consistent by itself: a rolled-back step need not restore it */
    double dt;              /* step length of ad_bd (0: none yet) */
    double ad_bd[ROWS_MAX]; /* [Ad | Bd] rows of expm */
    /* model exchange (model_me_setup): [Phi | Gamma](Ts / 2^j), j = 0..halvings (-1: none) */
    int halvings;
    int poly_terms; /* terms of y's polynomial: 18 for a balanced |M Ts / 2| < 1, 26 below 2, else 0 (none) */
    double halves[HALVINGS_MAX][ROWS_MAX];
    /* model exchange (no co-simulation step changes it): u sampled at the time events k Ts, the inputs of A, B held */
    Sampler me;
    double w[INPUTS_MAX];
    double tau; /* x_tau = x(t_k + tau), the last one asked for (0: none) */
    double x_tau[STATES_MAX];
    int poly_ready;                            /* y_poly and v_poly are of this x_k and w_k */
    double y_poly[POLY_MAX], v_poly[POLY_MAX]; /* C and the pole's row of M^j z(Ts/2) / j! */
    /* what a step changes (model_mutable_offset) */
    BoucWen bw;
    double x[STATES_MAX];
    double u_last, elapsed; /* the slew limiter's previous sample and its age [s] */
    long long noise_k;      /* the step whose noise sample is in noise (-1: none) */
    double noise;           /* outputs are asked for twice a step: draw it once */
};
const size_t model_state_size = sizeof(struct ModelState);
const size_t model_mutable_offset = offsetof(struct ModelState, bw);

/* Routh-Hurwitz for s^4 + c1 s^3 + c2 s^2 + c3 s + c4: all poles in the open left
 * half-plane (Python: max real part of numpy.roots < 0). */
static int hurwitz(const double c[5]) {
    double c1 = c[1], c2 = c[2], c3 = c[3], c4 = c[4];
    double d2 = c1 * c2 - c3;
    return c1 > 0.0 && c2 > 0.0 && c3 > 0.0 && c4 > 0.0 && d2 > 0.0 && d2 * c3 - c1 * c1 * c4 > 0.0;
}

/* M = [[A, B], [0, 0]] dt, (n + inputs) square. */
static void augmented_matrix(const ModelState *m, double dt, double *M) {
    int n = m->n, w = m->n + m->inputs;
    for (int i = 0; i < w * w; i++) M[i] = 0.0;
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < n; j++) M[w * i + j] = m->A[i][j] * dt;
        for (int q = 0; q < m->inputs; q++) M[w * i + n + q] = m->B[q][i] * dt;
    }
}

/* expm([[A, B], [0, 0]] dt): its first n rows are [Ad | Bd] (PiezoPlant.propagator), into out. */
static void propagator_rows(const ModelState *m, double dt, double *out) {
    int w = m->n + m->inputs;
    double M[EXPM_MAX * EXPM_MAX], E[EXPM_MAX * EXPM_MAX];
    augmented_matrix(m, dt, M);
    expm(w, M, E);
    for (int i = 0; i < m->n * w; i++) out[i] = E[i];
}

/* The step's [Ad | Bd] of dt, kept with its length. */
static void propagator(ModelState *m, double dt) {
    propagator_rows(m, dt, m->ad_bd);
    m->dt = dt;
}

/* out = [Ad | Bd] [x; w]: each row left to right, as Python sums it (PiezoPlant.step). */
static void advance(const ModelState *m, const double *a, const double x[], const double w[], double out[]) {
    int states = m->n, inputs = m->inputs, width = m->n + m->inputs;
    /* loops of at most STATES_MAX and INPUTS_MAX passes that leave at the plant's size: compilers
     * unroll them into straight code, where loops over the size alone are vectorised with
     * run-time overlap tests and tails that cost more than the plant's few products */
    for (int i = 0; i < STATES_MAX; i++) {
        if (i >= states) break;
        const double *row = a + i * width;
        double acc = row[0] * x[0];
        for (int j = 1; j < STATES_MAX; j++) {
            if (j >= states) break;
            acc += row[j] * x[j];
        }
        for (int q = 0; q < INPUTS_MAX; q++) {
            if (q >= inputs) break;
            acc += row[states + q] * w[q];
        }
        out[i] = acc;
    }
}

/* components/model/plant.py augmented(): P_n's companion form, the mode at its input,
 * the pole in front. */
static void augment(ModelState *m, double gain_error, int mode, double w_m, double zeta, double g, double w_a) {
    int n = 4 + (mode ? 2 : 0) + (w_a != 0.0 ? 1 : 0);
    double into[STATES_MAX];
    for (int i = 0; i < STATES_MAX; i++) {
        into[i] = i < 4 ? m->B[0][i] : 0.0;
        for (int j = 0; j < STATES_MAX; j++)
            if (i >= 4 || j >= 4) m->A[i][j] = 0.0;
    }
    if (mode) {
        m->A[4][4] = -2.0 * zeta * w_m;
        m->A[4][5] = -w_m * w_m;
        m->A[5][4] = 1.0;
        for (int i = 0; i < 4; i++) m->A[i][4] = m->B[0][i] * (2.0 * zeta * w_m * g);
        into[4] = 1.0;
    }
    for (int i = 0; i < 4; i++) m->C[i] = m->C[i] * (1.0 + gain_error);
    m->n = n;
    m->pole = w_a != 0.0;
    if (!m->pole) {
        for (int i = 0; i < n; i++) m->B[0][i] = into[i];
        m->inputs = 1;
        return;
    }
    for (int i = 0; i < n - 1; i++) m->A[i][n - 1] = into[i];
    m->A[n - 1][n - 1] = -w_a;
    for (int i = 0; i < n; i++) {
        m->B[0][i] = i == n - 1 ? w_a : 0.0;
        m->B[1][i] = into[i];
    }
    m->inputs = 2;
}

int model_setup(Instance *inst) {
    ModelState *m = state_of(inst);
    const double *v = vars(inst);
    static const struct {
        int vr;
        const char *name;
    } NOMINAL[] = {{VR_Pn_K, "Pn_K"},   {VR_Pn_z1, "Pn_z1"}, {VR_Pn_z0, "Pn_z0"}, {VR_Pn_a1, "Pn_a1"},
                   {VR_Pn_a0, "Pn_a0"}, {VR_Pn_b1, "Pn_b1"}, {VR_Pn_b0, "Pn_b0"}};
    double alpha = v[VR_bw_alpha], beta = v[VR_bw_beta], gamma = v[VR_bw_gamma];
    double asymmetry = v[VR_asymmetry];
    if (!check_positive(inst, "u_max", v[VR_u_max]) || !check_positive(inst, "bw_alpha", alpha) ||
        !check_positive(inst, "bw_beta", beta) || !check_in_range(inst, "bw_gamma", gamma, -beta, beta) ||
        !check_greater(inst, "bw_gamma", gamma, "-bw_beta", -beta) || !check_finite(inst, "asymmetry", asymmetry))
        return 0;
    if (fabs(asymmetry) >= 1.0) return refuse(inst, "asymmetry = %g must be in (-1, 1)", asymmetry);
    if (!check_non_negative(inst, "noise_std", v[VR_noise_std])) return 0;
    if (v[VR_seed] < 0.0) return refuse(inst, "seed = %.0f must be an integer >= 0", v[VR_seed]);
    for (size_t i = 0; i < sizeof NOMINAL / sizeof NOMINAL[0]; i++)
        if (!check_finite(inst, NOMINAL[i].name, v[NOMINAL[i].vr])) return 0;
    /* components/model/plant.py nominal_tf, then companion_ss (= scipy.signal.tf2ss) */
    double K = v[VR_Pn_K], z1 = v[VR_Pn_z1], z0 = v[VR_Pn_z0];
    double a1 = v[VR_Pn_a1], a0 = v[VR_Pn_a0], b1 = v[VR_Pn_b1], b0 = v[VR_Pn_b0];
    double num[5] = {0.0, 0.0, K, K * z1, K * z0};
    double den[5] = {1.0, a1 + b1, (b0 + a1 * b1) + a0, a1 * b0 + a0 * b1, a0 * b0};
    if (!hurwitz(den))
        return refuse(
            inst,
            "P_n poles are not all in the left half-plane (Routh-Hurwitz test on s^4 + %g s^3 + %g s^2 + %g s + %g)",
            den[1], den[2], den[3], den[4]);
    if (!check_positive(inst, "sensor_gain", v[VR_sensor_gain])) return 0;
    /* the amplifier and the mismatch, checked in PiezoPlant's order */
    double gain_error = v[VR_gain_error];
    if (!check_non_negative(inst, "amp_bandwidth", v[VR_amp_bandwidth]) ||
        !check_non_negative(inst, "slew_rate", v[VR_slew_rate]) || !check_finite(inst, "gain_error", gain_error))
        return 0;
    if (gain_error <= -1.0) return refuse(inst, "gain_error = %g must be > -1", gain_error);
    if (!check_positive(inst, "mode_frequency", v[VR_mode_frequency]) ||
        !check_positive(inst, "mode_damping", v[VR_mode_damping]) ||
        !check_non_negative(inst, "mode_gain", v[VR_mode_gain]))
        return 0;
    int lead = 2; /* leading zeros of num are dropped, as companion_ss does */
    while (lead < 5 && num[lead] == 0.0) num[lead++] = 0.0;
    for (int i = 0; i < 4; i++) {
        for (int j = 0; j < 4; j++) m->A[i][j] = i == 0 ? -den[j + 1] : (j == i - 1 ? 1.0 : 0.0);
        m->B[0][i] = i == 0 ? 1.0 : 0.0;
        m->C[i] = num[i + 1] - num[0] * den[i + 1];
    }
    augment(m, gain_error, v[VR_mode_gain] != 0.0, 2.0 * PI * v[VR_mode_frequency], v[VR_mode_damping], v[VR_mode_gain],
            2.0 * PI * v[VR_amp_bandwidth]);
    m->u_max = v[VR_u_max];
    m->slew_rate = v[VR_slew_rate];
    m->hysteresis = v[VR_hysteresis] != 0.0;
    m->noise_std = v[VR_noise_std];
    m->seed = (uint64_t)v[VR_seed];
    m->sensor_gain = v[VR_sensor_gain];
    m->bw.a_up = alpha * (1.0 + asymmetry);
    m->bw.a_down = alpha * (1.0 - asymmetry);
    m->bw.beta = beta;
    m->bw.gamma = gamma;
    m->bw.h = m->bw.u_last = 0.0;
    for (int i = 0; i < STATES_MAX; i++) m->x[i] = 0.0;
    m->u_last = 0.0;
    m->noise_k = -1;
    m->elapsed = MODEL_DEFAULT_STEP;   /* PiezoPlant at rest: Ts before the first step */
    propagator(m, MODEL_DEFAULT_STEP); /* the usual step, ready before the first doStep */
    m->tau = 0.0;
    return 1;
}

/* u_c(k): u saturated at +-u_max (Python's min(max(u, -u_max), u_max)), then
 * slew-limited against the previous sample (PiezoPlant._input). */
static double command(const ModelState *m, double u) {
    double v = -m->u_max > u ? -m->u_max : u;
    v = m->u_max < v ? m->u_max : v;
    if (m->slew_rate != 0.0) {
        double limit = m->slew_rate * m->elapsed;
        if (v - m->u_last > limit) return m->u_last + limit;
        if (v - m->u_last < -limit) return m->u_last - limit;
    }
    return v;
}

/* v(t_k): the pole's state, or u_c without it (PiezoPlant._voltage). */
static double voltage(const ModelState *m, double u_c) { return m->pole ? m->x[m->n - 1] : u_c; }

/* Sensor noise sample k, drawn once per sample. */
static double noise_at(ModelState *m, long long k) {
    if (m->noise_k != k) {
        m->noise = m->noise_std != 0.0 ? m->noise_std * standard_normal(m->seed, (uint64_t)k) : 0.0;
        m->noise_k = k;
    }
    return m->noise;
}

/* Commit the jump to u(k), held over dt: the inputs w of [A | B] (the command into
 * the pole, or u_eff = v - h without it; Bouc-Wen by its closed form). */
static void sample_input(ModelState *m, double u_in, double dt, double w[]) {
    double u = command(m, u_in);
    m->u_last = u;
    m->elapsed = dt;
    if (m->pole) {
        w[0] = u;
        w[1] = -(m->hysteresis ? bouc_wen_commit(&m->bw, m->x[m->n - 1]) : 0.0);
    } else {
        if (m->hysteresis) u -= bouc_wen_commit(&m->bw, u);
        w[0] = u;
    }
}

void model_outputs(Instance *inst) {
    ModelState *m = state_of(inst);
    double *v = vars(inst);
    double u = voltage(m, command(m, v[VR_u]));
    const double *c = m->C, *x = m->x;
    double s = c[0] * x[0] + c[1] * x[1] + c[2] * x[2] + c[3] * x[3];
    v[VR_y] = s + noise_at(m, steps_taken(inst));
    v[VR_displacement] = s / m->sensor_gain;
    v[VR_h] = m->hysteresis ? bouc_wen_peek(&m->bw, u) : 0.0;
    v[VR_u_amp] = u;
}

/* Commit the jump to u(k) and hold the inputs over dt (PiezoPlant.step). */
int model_step(Instance *inst, long long n, double dt) {
    ModelState *m = state_of(inst);
    (void)n;
    if (dt != m->dt) {                      /* rounding takes ~15 multiplications: new lengths only */
        dt = snapped_step(dt);              /* steps a master rounded differently share one propagator */
        if (dt != m->dt) propagator(m, dt); /* no allocation: fixed-size work arrays */
    }
    double w[INPUTS_MAX], x[STATES_MAX] = {0.0}; /* past the n states, 0 as model_setup leaves m->x */
    sample_input(m, vars(inst)[VR_u], dt, w);
    advance(m, m->ad_bd, m->x, w, x);
    memcpy(m->x, x, sizeof x); /* a copy of constant size: inline, where n states were a library call */
    return 1;
}

/* --- model exchange ------------------------------------------------------------------
 * No continuous states: between the time events k Ts (Ts the default step) the plant is LTI
 * (components/model/plant.py augmented(): P_n of eq. plantnominal times (1 + gain_error), the
 * extra mode, the amplifier pole) under the held input w, so its solution is closed form,
 *     x(t_k + tau) = Phi(tau) x_k + Gamma(tau) w_k,  [Phi | Gamma] = first rows of expm([[A, B], [0, 0]] tau),
 * and x_k is a discrete state. This realization rather than states for the importer's solver:
 * the samples change no state, so an importer neither stops nor restarts its solver there
 * (FMI 2.0.4: valuesOfContinuousStatesChanged false) and integrates across the jumps of w;
 * with the plant as continuous states fmusim's CVODE is 2 % off at its default tolerance, and no
 * nominal fixes a missed jump.
 * Held input, closed form: exact at any tolerance, and x(t_k), y(t_k) have the co-simulation
 * kind's bits (the event advances x by model_step's propagator and row sums).
 * The event at t_k advances x_(k-1) over Ts with w_(k-1) (none before the first sample), then
 * takes u(k): clip, slew limit, the Bouc-Wen jump by its closed form (sample_input), so h changes
 * at events only; the sensor noise sample k is drawn at the same event.
 * Between the events the outputs are asked for at every solver stage of a host's loop: y and the
 * pole's state are their Taylor polynomials in tau - Ts/2 (poly_terms terms, the coefficients once
 * per interval from x(t_k + Ts/2)), some 40 operations in place of an expm for every new tau. Other
 * times, or a plant too fast for POLY_MAX terms: tau split into its binary digits of Ts, tau =
 * sum_j b_j Ts / 2^j + r (each subtraction exact), x through the [Phi | Gamma] of those halvings,
 * computed once by expm, then a short Taylor series over the remainder r, the balanced |M r| < 2^-9. */

int model_me_setup(Instance *inst) {
    ModelState *m = state_of(inst);
    double M[EXPM_MAX * EXPM_MAX];
    augmented_matrix(m, MODEL_DEFAULT_STEP, M);
    int halvings = expm_squarings(m->n + m->inputs, M) + 8; /* balanced |M Ts / 2^halvings| < 2^-9 */
    m->halvings = halvings < HALVINGS_MAX ? halvings : -1;  /* beyond: expm for each tau */
    m->poly_terms = halvings - 8 <= 2 ? 18 : halvings - 8 == 3 ? 26 : 0;
    if (m->halvings < 1) m->poly_terms = 0;
    m->poly_ready = 0;
    for (int j = 0; j <= m->halvings; j++) propagator_rows(m, ldexp(MODEL_DEFAULT_STEP, -j), m->halves[j]);
    m->me.samples = 0;
    m->w[0] = m->w[1] = 0.0;
    m->tau = 0.0;
    return 1;
}

MODEL_ME_NO_STATES

/* out = the first rows of expm(M r) [x; w], TAYLOR_TERMS terms of the series summed in order. */
static void taylor(const ModelState *m, double r, const double x[], double out[]) {
    int n = m->n;
    double t[STATES_MAX], next[STATES_MAX];
    for (int i = 0; i < n; i++) {
        double acc = m->A[i][0] * x[0];
        for (int j = 1; j < n; j++) acc += m->A[i][j] * x[j];
        for (int q = 0; q < m->inputs; q++) acc += m->B[q][i] * m->w[q];
        t[i] = acc * r;
        out[i] = x[i] + t[i];
    }
    for (int k = 2; k <= TAYLOR_TERMS; k++) {
        for (int i = 0; i < n; i++) {
            double acc = m->A[i][0] * t[0];
            for (int j = 1; j < n; j++) acc += m->A[i][j] * t[j];
            next[i] = acc * r / (double)k;
        }
        for (int i = 0; i < n; i++) {
            t[i] = next[i];
            out[i] += t[i];
        }
    }
}

/* x(t_k + tau) = Phi(tau) x_k + Gamma(tau) w_k into x_tau, kept for the same tau; tau = 0: x_k. */
static const double *state_at(ModelState *m, double tau) {
    if (tau == 0.0) return m->x;
    if (same_bits(tau, m->tau)) return m->x_tau;
    if (m->halvings < 0 || !(tau > 0.0 && tau < 2.0 * MODEL_DEFAULT_STEP)) {
        double rows[ROWS_MAX]; /* no table, or not between this sample and the next: expm itself */
        propagator_rows(m, tau, rows);
        advance(m, rows, m->x, m->w, m->x_tau);
    } else {
        double r = tau, h = MODEL_DEFAULT_STEP, z[STATES_MAX], next[STATES_MAX];
        for (int i = 0; i < m->n; i++) z[i] = m->x[i];
        for (int j = 0; j <= m->halvings; j++, h *= 0.5) { /* h = Ts / 2^j, exactly */
            if (r >= h) {                                  /* h <= r < 2 h: r - h is exact (Sterbenz) */
                advance(m, m->halves[j], z, m->w, next);
                for (int i = 0; i < m->n; i++) z[i] = next[i];
                r -= h;
            }
        }
        if (r > 0.0) taylor(m, r, z, m->x_tau);
        else
            for (int i = 0; i < m->n; i++) m->x_tau[i] = z[i];
    }
    m->tau = tau;
    return m->x_tau;
}

/* The Taylor coefficients of C x and of the pole's state at t_k + Ts/2: z(Ts/2) through the
 * halving's [Phi | Gamma], then t_j = M^j z / j! as in taylor(). */
static void polynomial(ModelState *m) {
    int n = m->n;
    double t[STATES_MAX], next[STATES_MAX];
    const double *c = m->C;
    advance(m, m->halves[1], m->x, m->w, t);
    for (int k = 0; k < m->poly_terms; k++) {
        if (k) {
            for (int i = 0; i < n; i++) {
                double acc = m->A[i][0] * t[0];
                for (int j = 1; j < n; j++) acc += m->A[i][j] * t[j];
                if (k == 1)
                    for (int q = 0; q < m->inputs; q++) acc += m->B[q][i] * m->w[q];
                next[i] = acc / (double)k;
            }
            for (int i = 0; i < n; i++) t[i] = next[i];
        }
        m->y_poly[k] = c[0] * t[0] + c[1] * t[1] + c[2] * t[2] + c[3] * t[3];
        m->v_poly[k] = t[n - 1];
    }
    m->poly_ready = 1;
}

/* sum_k p[k] d^k by Horner. */
static double horner(const double *p, int terms, double d) {
    double acc = p[terms - 1];
    for (int k = terms - 2; k >= 0; k--) acc = acc * d + p[k];
    return acc;
}

/* Before the first sample the outputs are the co-simulation kind's at k = 0; then y = C x(t) +
 * noise k, h held, u_amp the pole's state at t (or the held command). */
void model_me_outputs(Instance *inst) {
    ModelState *m = state_of(inst);
    if (m->me.samples == 0) {
        model_outputs(inst);
        return;
    }
    double *v = vars(inst), s, amp;
    double t_k = start_time_of(inst) + (double)(m->me.samples - 1) * MODEL_DEFAULT_STEP;
    double tau = time_at(inst, 0) - t_k;
    if (tau > 0.0 && tau <= MODEL_DEFAULT_STEP * (1.0 + 0x1p-10) && m->poly_terms) { /* this interval */
        if (!m->poly_ready) polynomial(m);
        double d = tau - 0.5 * MODEL_DEFAULT_STEP;
        s = horner(m->y_poly, m->poly_terms, d);
        amp = m->pole ? horner(m->v_poly, m->poly_terms, d) : m->u_last;
    } else {
        const double *x = state_at(m, tau), *c = m->C;
        s = c[0] * x[0] + c[1] * x[1] + c[2] * x[2] + c[3] * x[3];
        amp = m->pole ? x[m->n - 1] : m->u_last;
    }
    v[VR_y] = s + noise_at(m, m->me.samples - 1);
    v[VR_displacement] = s / m->sensor_gain;
    v[VR_h] = m->hysteresis ? m->bw.h : 0.0;
    v[VR_u_amp] = amp;
}

/* Each due sample: x over Ts with the held w (model_step's operations), then u(k) sampled. */
void model_event_update(Instance *inst, int *states_changed) {
    ModelState *m = state_of(inst);
    *states_changed = 0;
    for (; sampler_due(inst, &m->me, MODEL_DEFAULT_STEP); m->me.samples++) {
        if (m->me.samples) {
            double x[STATES_MAX];
            if (m->dt != MODEL_DEFAULT_STEP) propagator(m, MODEL_DEFAULT_STEP);
            advance(m, m->ad_bd, m->x, m->w, x);
            for (int i = 0; i < m->n; i++) m->x[i] = x[i];
        }
        sample_input(m, vars(inst)[VR_u], MODEL_DEFAULT_STEP, m->w);
        m->tau = 0.0; /* x_tau and the polynomials were of the last x_k */
        m->poly_ready = 0;
    }
}

double model_me_next_time_event(Instance *inst) { return sampler_next(inst, &state_of(inst)->me, MODEL_DEFAULT_STEP); }

/* The outputs are functions of the time and the discrete state after the first sample: 0 along u.
 * Before it they are model_outputs' functions of u: y and displacement not, u_amp through the
 * clip (1 inside +-u_max) and the slew limit (0 where it limits) unless the pole holds it, h
 * through Bouc-Wen's slope (bouc_wen_slope). */
void model_me_directional(Instance *inst, const double s[], double d[]) {
    const ModelState *m = state_of(inst);
    d[VR_y] = d[VR_displacement] = d[VR_u_amp] = d[VR_h] = 0.0;
    if (m->me.samples || m->pole) return;
    double u = vars(inst)[VR_u], u_c = command(m, u);
    int passes = -m->u_max < u && u < m->u_max && u_c == u; /* neither clipped nor slew-limited */
    double du_amp = passes ? s[VR_u] : 0.0;
    d[VR_u_amp] = du_amp;
    d[VR_h] = m->hysteresis ? bouc_wen_slope(&m->bw, u_c) * du_amp : 0.0;
}

MODEL_NO_OWN_EVENTS
