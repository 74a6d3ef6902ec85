/* CgLp reset element (paper section 3.4): SORE R (eq. Reset-lag) with its
 * states reset (x_R -> gamma x_R, A_rho of eq. Arhocglp) at the instants the
 * trigger gives, in series with the Tustin lead L (eq. Linear-lead).
 * Same operations as components/model/reset_element.py ResetElement and Trigger and
 * components/model/cglp.py CgLp; see their docstrings for the rules and why. */
#include "portable.h"

#include <math.h>

#include "checks.h"
#include "df2t.h"
#include "sore.h"

#define TOL 1e-9       /* [samples] reset_element.TOL */
#define MAX_INSTANTS 4 /* reset_element.MAX_INSTANTS */

typedef struct {
    double last_sign, last_reset, next_j;
} TriggerState; /* Trigger.state */
typedef struct {
    double theta, level;
    int exact;
} Instant; /* exact: level known */

/* advance() at the inputs e, r from the state as it is: the outputs need it and
 * the step that follows commits it (components/model/reset_element.py ResetElement._pending) */
typedef struct {
    int valid, resets;
    double e, r, x[2];
    TriggerState trigger;
} Pending;

struct ModelState {
    Sore sore;           /* SORE's A and B, sore_matrices */
    RampPropagator full; /* over a whole sample: exact (method 0) or trapezoid */
    Df2t lead;
    double gamma, Ts, band, dwell, period, phase; /* dwell in samples */
    int external, method;
    /* model exchange (no co-simulation step changes it): the continuous CgLp of eq. Arhocglp */
    double xc[4];                /* x_R (SORE), x_L (lead) */
    double sigma;                /* the trigger's last non-zero sign (0: none yet) */
    int inside;                  /* reset band: e was inside [-delta, delta] at the last event */
    double last_reset, next_j;   /* time of the last reset; the next fixed instant's index */
    double c[4], wf, dwell_time; /* C_r of eq. Arhocglp; omega_f; dwell [s] */
    /* what a step changes (model_mutable_offset) */
    Df2tState lead_x;
    double x[2], e_prev, r_prev;
    TriggerState trigger;
    long long k;
    int reset_count;
    Pending pending;
};
const size_t model_state_size = sizeof(struct ModelState);
const size_t model_mutable_offset = offsetof(struct ModelState, lead_x);

/* lead_tf + lead_tustin: L's bilinear equivalent, unnormalised. */
static void bilinear(double c0, double c1, double c2, double K, double K2, double out[3]) {
    out[0] = c0 * K2 + c1 * K + c2;
    out[1] = 2.0 * (c2 - c0 * K2);
    out[2] = c0 * K2 - c1 * K + c2;
}

static int check_trigger(Instance *inst, const double *v, double Ts) {
    double period = v[VR_reset_period], method = v[VR_method];
    if (!check_non_negative(inst, "reset_band", v[VR_reset_band]) ||
        !check_non_negative(inst, "dwell_time", v[VR_dwell_time]) || !check_non_negative(inst, "reset_period", period))
        return 0;
    if (period > 0.0 && period < Ts) return refuse(inst, "reset_period = %g must be 0 (off) or >= Ts = %g", period, Ts);
    if (!check_non_negative(inst, "reset_phase", v[VR_reset_phase])) return 0;
    if (method != 0.0 && method != 1.0) return refuse(inst, "method = %g must be 0 (exact) or 1 (sampled)", method);
    return 1;
}

int model_setup(Instance *inst) {
    ModelState *m = state_of(inst);
    const double *v = vars(inst);
    double omega_r = v[VR_omega_r], zeta_r = v[VR_zeta_r], omega_f = v[VR_omega_f];
    double alpha = v[VR_alpha], gamma = v[VR_gamma], Ts = v[VR_Ts];
    if (!check_positive(inst, "omega_r", omega_r) || !check_positive(inst, "zeta_r", zeta_r) ||
        !check_positive(inst, "alpha", alpha) || !check_greater(inst, "omega_f", omega_f, "omega_r", omega_r) ||
        !check_in_range(inst, "gamma", gamma, -1.0, 1.0) || !check_positive(inst, "Ts", Ts) ||
        !check_trigger(inst, v, Ts))
        return 0;
    Sore sore = {0.0, 1.0, -(omega_r * omega_r), -2.0 * zeta_r * omega_r, 0.0, omega_r * omega_r};
    m->sore = sore;
    m->method = (int)v[VR_method];
    m->full = m->method == 0 ? sore_ramp_propagator(&m->sore, Ts) : sore_trapezoid(&m->sore, Ts);
    double w_ra = alpha * omega_r, ratio = omega_f / w_ra, g = ratio * ratio; /* products, not libm's pow */
    double K = 2.0 / Ts, K2 = K * K, b[3], a[3];
    bilinear(g * 1.0, g * (2.0 * zeta_r * w_ra), g * (w_ra * w_ra), K, K2, b);
    bilinear(1.0, 2.0 * omega_f, omega_f * omega_f, K, K2, a);
    if (!df2t_setup(inst, &m->lead, b, a, 3, "lead b", "lead a", "CgLp lead")) return 0;
    m->x[0] = m->x[1] = 0.0;
    m->e_prev = m->r_prev = 0.0;
    m->trigger.last_sign = 0.0;
    m->trigger.last_reset = -INFINITY;
    m->trigger.next_j = 0.0;
    m->k = 0;
    m->reset_count = 0;
    m->gamma = gamma;
    m->Ts = Ts;
    m->band = v[VR_reset_band];
    m->dwell = v[VR_dwell_time] / Ts;
    m->period = v[VR_reset_period];
    m->phase = v[VR_reset_phase];
    m->external = v[VR_external_reset] != 0.0;
    return 1;
}

static void apply(const RampPropagator *r, const double x0[2], double e0, double e1, double x[2]) {
    double y0 = r->p00 * x0[0] + r->p01 * x0[1] + r->g0[0] * e0 + r->g1[0] * e1;
    double y1 = r->p10 * x0[0] + r->p11 * x0[1] + r->g0[1] * e0 + r->g1[1] * e1;
    x[0] = y0;
    x[1] = y1;
}

/* R over a fraction h of the sample (ResetElement._propagate). */
static void propagate(const ModelState *m, double x[2], double e0, double e1, double h) {
    if (h <= 0.0) return;
    RampPropagator r = sore_ramp_propagator(&m->sore, h);
    apply(&r, x, e0, e1, x);
}

/* The jump of eq. GReset on R's states, x_R -> A_rho x_R = gamma x_R (ResetElement._jump): the
 * one place CgLp applies it, in co-simulation (advance) and in model exchange (model_event_update). */
static void jump(const ModelState *m, double x_R[2]) {
    x_R[0] = m->gamma * x_R[0];
    x_R[1] = m->gamma * x_R[1];
}

static double snap(double s) {
    double r = floor(s + 0.5);
    return fabs(s - r) <= TOL ? r : s;
}

/* Trigger._candidates + Trigger.instants for the interval (k-1, k] with trigger
 * input e0 at k-1 and e1 at k: the accepted resets, the trigger state after. */
static int instants(const ModelState *m, double e0, double e1, Instant out[], TriggerState *t) {
    Instant found[MAX_INSTANTS];
    int n_found = 0, n = 0;
    double k = (double)m->k;
    *t = m->trigger;
    if (m->period > 0.0) {
        while (n_found < MAX_INSTANTS) {
            double pos = snap((m->phase + t->next_j * m->period) / m->Ts);
            if (pos > k) break;
            Instant at = {pos - (double)(m->k - 1), 0.0, 0};
            found[n_found++] = at;
            t->next_j += 1.0;
        }
    } else if (m->band > 0.0) {
        double d = m->band;
        if (fabs(e0) > d && (fabs(e1) <= d || (e0 > 0.0) != (e1 > 0.0))) {
            double level = e0 > 0.0 ? d : -d;
            Instant at = {(e0 - level) / (e0 - e1), level, 1};
            found[n_found++] = at;
        }
    } else {
        int sign = (e1 > 0.0) - (e1 < 0.0);
        if (sign != 0 && t->last_sign != 0.0 && (double)sign != t->last_sign) {
            Instant at = {e0 != 0.0 ? e0 / (e0 - e1) : 0.0, 0.0, 1};
            found[n_found++] = at;
        }
    }
    for (int i = 0; i < n_found; i++) {
        if (m->method == 1) found[i].theta = 1.0;
        double pos = (double)(m->k - 1) + found[i].theta;
        if (pos - t->last_reset < m->dwell - TOL) continue; /* time regularisation */
        out[n++] = found[i];
        t->last_reset = pos;
    }
    if (e1 != 0.0) t->last_sign = copysign(1.0, e1);
    return n;
}

/* R's state at the next sample for input e and trigger input r
 * (ResetElement._advance); returns the number of resets. */
static int advance(const ModelState *m, double e, double r, double x[2], TriggerState *t) {
    Instant at[MAX_INSTANTS];
    int n = instants(m, m->r_prev, m->external ? r : e, at, t);
    double e0 = m->e_prev;
    if (n == 0 || m->method == 1) {
        apply(&m->full, m->x, e0, e, x);
        for (int i = 0; i < n; i++) jump(m, x);
        return n;
    }
    double start = 0.0, e_start = e0;
    x[0] = m->x[0];
    x[1] = m->x[1];
    for (int i = 0; i < n; i++) {
        double theta = at[i].theta;
        /* u at the instant: the trigger's exact level when it watches u, else interpolated */
        double e_at = at[i].exact && !m->external ? at[i].level : theta == 1.0 ? e : e0 + theta * (e - e0);
        propagate(m, x, e_start, e_at, (theta - start) * m->Ts);
        jump(m, x);
        start = theta;
        e_start = e_at;
    }
    propagate(m, x, e_start, e, (1.0 - start) * m->Ts);
    return n;
}

/* advance(e, r), computed once for the outputs and the step after them */
static const Pending *pending(ModelState *m, double e, double r) {
    Pending *p = &m->pending;
    if (!(p->valid && same_bits(p->e, e) && same_bits(p->r, r))) {
        p->resets = advance(m, e, r, p->x, &p->trigger);
        p->e = e;
        p->r = r;
        p->valid = 1;
    }
    return p;
}

/* The fixed instants that reset in (k, k + frac] samples from the trigger state t after sample k
 * (Trigger.fixed_within): known in advance, counted from their own time; none for the other
 * triggers (located from the sample that closes their interval) nor for method 1. */
static int fixed_within(const ModelState *m, double frac, TriggerState t) {
    int n = 0;
    if (m->period <= 0.0 || m->method == 1 || frac <= 0.0) return 0;
    for (double j = t.next_j;; j += 1.0) {
        double pos = snap((m->phase + j * m->period) / m->Ts);
        if (pos - (double)m->k > frac + TOL) return n;
        if (pos - t.last_reset >= m->dwell - TOL) { /* time regularisation, as in instants */
            n++;
            t.last_reset = pos;
        }
    }
}

/* Fixed instant j on the sample grid (instant and fraction), as instants() places it: within TOL of
 * an instant it is that instant. */
static void fixed_position(const ModelState *m, double j, long long *k, double *frac) {
    double s = snap((m->phase + j * m->period) / m->Ts), whole = floor(s);
    *k = (long long)whole;
    *frac = s - whole;
}

/* CgLp's own events: its fixed reset instants (method 0; method 1 resets at the sample instants). */
int model_next_event(Instance *inst, long long k, double frac, long long *at_k, double *at_frac) {
    const ModelState *m = state_of(inst);
    if (m->period <= 0.0 || m->method == 1) return 0;
    for (double j = m->trigger.next_j;; j += 1.0) { /* the first not in a committed interval */
        fixed_position(m, j, at_k, at_frac);
        if (*at_k > k || (*at_k == k && *at_frac > frac)) return 1;
    }
}

void model_outputs(Instance *inst) {
    ModelState *m = state_of(inst);
    double *v = vars(inst);
    const Pending *p = pending(m, v[VR_u], v[VR_u_reset]);
    v[VR_y] = df2t_output(&m->lead, &m->lead_x, p->x[0]);
    v[VR_reset_count] = (double)(m->reset_count + p->resets + fixed_within(m, sample_fraction(inst), p->trigger));
}

int model_step(Instance *inst, long long n, double h) {
    ModelState *m = state_of(inst);
    double e = vars(inst)[VR_u], r = vars(inst)[VR_u_reset];
    (void)h;
    for (long long i = 0; i < n; i++) {
        const Pending *p = pending(m, e, r);
        int resets = p->resets;
        df2t_update(&m->lead, &m->lead_x, p->x[0]);
        m->x[0] = p->x[0];
        m->x[1] = p->x[1];
        m->e_prev = e;
        m->r_prev = m->external ? r : e;
        m->trigger = p->trigger;
        m->k += 1;
        m->pending.valid = 0; /* the state it was computed from has moved on */
        for (int j = 0; j < resets; j++) {
            m->reset_count += 1;
            log_event(inst, "reset #%d at t = %.6f s (input %.4g)", m->reset_count, time_at(inst, i), e);
        }
    }
    return 1;
}

/* --- model exchange: eq. GReset with the matrices of eq. Arhocglp ------------------
 * dx/dt = A_r x + B_r u with x = (x_R, x_L), y = C_r x; the reset
 * x_R -> gamma x_R (A_rho, gamma = 0 the paper's) is a state event.
 *
 * Rules (those of components/model/reset_element.py Trigger, zero crossing):
 * - the event indicator is z = sigma e, e the trigger input (u, or u_reset when
 *   external_reset) and sigma the sign of its last non-zero value at an event; z
 *   changes sign only when e crosses to the other side, and sigma, updated at the
 *   event alone, is the hysteresis that keeps a solver from chattering at the root:
 *   just after a reset z = sigma e >= 0 again. Before e was ever non-zero (sigma = 0)
 *   z = 1: there is nothing to cross yet, and an identically zero indicator troubles
 *   root finders;
 * - at an event (fmi2NewDiscreteStates) the element resets when e is non-zero and
 *   its sign differs from sigma, also when the input jumped across zero in event mode;
 * - an exact zero is no sign: touching zero and returning does not reset; starting at
 *   zero, the first non-zero sign arms the trigger without a reset;
 * - a crossing a host missed (an exact zero at the event, then the other side) is
 *   caught at the next fmi2CompletedIntegratorStep, which asks for an event (a step
 *   event); so is the first arming, at the first step where e is non-zero.
 * The other triggers, as the CS kind's:
 * - reset band delta > 0: the indicator is |e| - delta outside the band and
 *   delta - |e| inside it (the side seen at the last event: hysteresis again); the
 *   element resets on entering the band (|e| <= delta), or when e jumps across it
 *   at an event, not on leaving it; it starts inside (e = 0);
 * - fixed instants (reset_period > 0): time events at start + reset_phase +
 *   j reset_period, a reset at each; no state events;
 * - dwell time: a reset less than dwell_time after the last one is skipped (the
 *   sign or side reached is still taken).
 * method = 1 (sampled) has no meaning in continuous time and is refused. */

static double trigger_input(Instance *inst) {
    const double *v = vars(inst);
    return state_of(inst)->external ? v[VR_u_reset] : v[VR_u];
}

static double sign_of(double e) { return (double)((e > 0.0) - (e < 0.0)); }

/* C_r of eq. Arhocglp at the parameters as set (components/model/cglp.py cglp_matrices). */
static void output_row(const double *v, double c[4]) {
    double wf = v[VR_omega_f], w_ra = v[VR_alpha] * v[VR_omega_r], zeta = v[VR_zeta_r];
    double wf2 = wf * wf, w_ra2 = w_ra * w_ra;
    c[0] = wf2 / w_ra2;
    c[1] = 0.0;
    c[2] = wf2 - wf2 * wf2 / w_ra2;
    c[3] = 2.0 * wf2 * zeta / w_ra - 2.0 * wf2 * wf / w_ra2;
}

/* Refuse the triggers ME does not provide (one line each), set up C_r of eq. Arhocglp. */
int model_me_setup(Instance *inst) {
    ModelState *m = state_of(inst);
    const double *v = vars(inst);
    if (m->method == 1)
        return refuse(
            inst,
            "method = 1 (sampled) has no meaning in Model Exchange: the solver integrates CgLp in continuous time");
    output_row(v, m->c);
    m->wf = v[VR_omega_f];
    for (int i = 0; i < 4; i++) m->xc[i] = 0.0;
    m->sigma = 0.0;
    m->inside = 1;
    m->last_reset = -INFINITY;
    m->next_j = 0.0;
    m->dwell_time = v[VR_dwell_time];
    return 1;
}

void model_me_get_states(Instance *inst, double x[]) {
    const ModelState *m = state_of(inst);
    for (int i = 0; i < 4; i++) x[i] = m->xc[i];
}

void model_me_set_states(Instance *inst, const double x[]) {
    ModelState *m = state_of(inst);
    for (int i = 0; i < 4; i++) m->xc[i] = x[i];
}

/* A_r x + B_r u of eq. Arhocglp: the SORE (eq. Reset-lag) driven by u, the lead by x_R[1]. */
void model_me_derivatives(Instance *inst, double dx[]) {
    const ModelState *m = state_of(inst);
    const Sore *r = &m->sore;
    const double *x = m->xc;
    double e = vars(inst)[VR_u];
    dx[0] = r->a * x[0] + r->b * x[1] + r->b0 * e;
    dx[1] = r->c * x[0] + r->d * x[1] + r->b1 * e;
    dx[2] = x[3];
    dx[3] = x[0] - m->wf * m->wf * x[2] - 2.0 * m->wf * x[3];
}

/* components/model/cores.py state_nominals: each state's size for an input of 1 V (x_R 1 and omega_r,
 * x_L 1/omega_f^2 and 1/omega_f), or 1 / |c_i| where less: y = C_r x is ~1 V, and an error of the
 * nominal in x_i shows in y as c_i times it (c_0 = (omega_f / omega_ra)^2, the lead's gain above its
 * zeros; y a near-cancellation of x_R[0] and x_L). */
void model_me_nominals(Instance *inst, double nominal[]) {
    const double *v = vars(inst);
    double w_f = v[VR_omega_f], c[4];
    nominal[0] = 1.0;
    nominal[1] = v[VR_omega_r];
    nominal[2] = 1.0 / (w_f * w_f);
    nominal[3] = 1.0 / w_f;
    output_row(v, c);
    for (int i = 0; i < 4; i++)
        if (fabs(c[i]) * nominal[i] > 1.0) nominal[i] = 1.0 / fabs(c[i]);
}

/* A_r, B_r and C_r of eq. Arhocglp: the derivatives and y are linear in x and u. */
void model_me_directional(Instance *inst, const double s[], double d[]) {
    const ModelState *m = state_of(inst);
    const Sore *r = &m->sore;
    const double *x = s + VR_FIRST_STATE, *c = m->c;
    double e = s[VR_u], *dx = d + VR_FIRST_DERIVATIVE;
    dx[0] = r->a * x[0] + r->b * x[1] + r->b0 * e;
    dx[1] = r->c * x[0] + r->d * x[1] + r->b1 * e;
    dx[2] = x[3];
    dx[3] = x[0] - m->wf * m->wf * x[2] - 2.0 * m->wf * x[3];
    d[VR_y] = c[0] * x[0] + c[1] * x[1] + c[2] * x[2] + c[3] * x[3];
}

void model_me_event_indicators(Instance *inst, double z[]) {
    const ModelState *m = state_of(inst);
    double e = trigger_input(inst);
    if (m->period > 0.0) z[0] = 1.0; /* time events only */
    else if (m->band > 0.0) z[0] = m->inside ? m->band - fabs(e) : fabs(e) - m->band;
    else z[0] = m->sigma != 0.0 ? m->sigma * e : 1.0;
}

void model_me_outputs(Instance *inst) {
    const ModelState *m = state_of(inst);
    const double *x = m->xc, *c = m->c;
    double *v = vars(inst);
    v[VR_y] = c[0] * x[0] + c[1] * x[1] + c[2] * x[2] + c[3] * x[3];
    v[VR_reset_count] = (double)m->reset_count;
}

/* The time of fixed instant j. */
static double instant_time(const Instance *inst, const ModelState *m, double j) {
    return start_time_of(inst) + m->phase + j * m->period;
}

/* Reset candidates at this event under the trigger's rule; the trigger state moves on. */
static int candidates(Instance *inst, ModelState *m, double e) {
    double s = sign_of(e);
    int n = 0;
    if (m->period > 0.0) {
        while (time_at(inst, 0) >= instant_time(inst, m, m->next_j) - TOL * m->Ts) {
            m->next_j += 1.0;
            n++;
        }
    } else if (m->band > 0.0) {
        int inside = fabs(e) <= m->band, across = s != 0.0 && m->sigma != 0.0 && s != m->sigma;
        n = !m->inside && (inside || across);
        m->inside = inside;
    } else {
        n = s != 0.0 && m->sigma != 0.0 && s != m->sigma;
    }
    if (s != 0.0) m->sigma = s;
    return n;
}

/* The jump of eq. GReset, x_R -> A_rho x_R (xc[0], xc[1]), at each accepted candidate. */
void model_event_update(Instance *inst, int *states_changed) {
    ModelState *m = state_of(inst);
    double e = trigger_input(inst), t = time_at(inst, 0);
    *states_changed = 0;
    for (int n = candidates(inst, m, e); n > 0; n--) {
        if (t - m->last_reset < m->dwell_time - TOL * m->Ts) continue; /* time regularisation */
        jump(m, m->xc);
        m->reset_count += 1;
        m->last_reset = t;
        *states_changed = 1;
        log_event(inst, "reset #%d at t = %.9f s (input %.4g)", m->reset_count, t, e);
    }
}

/* An event is due when the trigger is to be armed or a crossing went unnoticed. */
int model_me_step_event(Instance *inst) {
    const ModelState *m = state_of(inst);
    double e = trigger_input(inst), s = sign_of(e);
    if (m->period > 0.0) return 0;
    if (m->band > 0.0) return (fabs(e) <= m->band) != m->inside;
    return s != 0.0 && s != m->sigma;
}

double model_me_next_time_event(Instance *inst) {
    const ModelState *m = state_of(inst);
    return m->period > 0.0 ? instant_time(inst, m, m->next_j) : INFINITY;
}
