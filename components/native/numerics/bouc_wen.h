/* Rate-independent Bouc-Wen hysteresis, exact over input jumps (components/model/hysteresis.py). */
#ifndef RDOB_BOUC_WEN_H
#define RDOB_BOUC_WEN_H

typedef struct {
    double a_up, a_down, beta, gamma; /* alpha (1 +- asymmetry), beta, gamma */
    double h, u_last;
} BoucWen;

/* h after a jump of the input to u, not committed (BoucWen.peek). */
/* d bouc_wen_peek / du: dh/dv = rate - k h at the travel's end (v = sign(du) du); at du = 0, where
 * the two branches meet, the rising one's. */
double bouc_wen_slope(const BoucWen *bw, double u);

double bouc_wen_peek(const BoucWen *bw, double u);

/* Make the jump to u; returns the new h (BoucWen.commit). */
double bouc_wen_commit(BoucWen *bw, double u);

#endif
