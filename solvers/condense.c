/* Condensing of the Gauss-Newton QP of swmrctl's OCP, numerically, in O(N^2) flops.
 *
 * The stage blocks (from one compiled CasADi function of (w_bar, p), O(N) in size) are
 *   x_{j+1} = A_j x_j + B_j u_j - h_{j+1}  (delta form, delta x_0 = -h_0),
 *   cost   sum_j ||r_j + Rx_j dx_j + Ru_j du_j||^2, given as Qxx = Rx'Rx, Qux = Ru'Rx, Quu = Ru'Ru,
 *          qx = Rx'r, qu = Ru'r per node (node N: no input),
 *   rows   g_r + Gx_r dx_n(r) + Gu_r du_n(r) of every inequality row r (n(r) its node).
 * With dx_j = G_j du + c_j (G_j: NX x nu, nonzero in its first NU j columns only):
 *   H = 2 (sum_j G_j'Qxx_j G_j + K + K' + blkdiag Quu_j), K's block row j = Qux_j G_j,
 *   f = 2 (sum_j G_j'(Qxx_j c_j + qx_j) + E_j'(Qux_j c_j + qu_j)),
 * and sum_j G_j'Qxx_j G_j has block row i = B_i' Z_{i+1}, Z_j = Qxx_j G_j + A_j' Z_{j+1}, Z_N = Qxx_N G_N
 * (so that no N^3 sum is formed). Every matrix is row-major. Only the lower block triangle of H is
 * computed; the upper one is its mirror.
 */
#include <string.h>

#define NX 6
#define NU 3

typedef struct {
    int N, ng, nb;  /* nb: the number of inputs of du with a finite box */
    const int *row_node, *box;  /* ng: the node of each inequality row; nb: those inputs */
    const double *A, *B, *h;  /* N x NX x NX, N x NX x NU, (N+1) x NX */
    const double *Qxx, *Qux, *Quu, *qx, *qu;  /* (N+1) x NX x NX, N x NU x NX, N x NU x NU, (N+1) x NX, N x NU */
    const double *Gx, *Gu, *g;  /* ng x NX, ng x NU, ng */
    const double *lbg, *ubg, *lbu, *ubu, *u_bar;  /* ng, ng, nu, nu, nu */
    double *M;  /* nw x nu: rows of every dx_j (G_j; after swmrctl_factor, in v), then du's (X, written there) */
    double *m;  /* nw: c_j, then zeros */
    double *H, *f;  /* nu x nu, nu */
    double *lower, *upper;  /* nu + ng: the box of du, then the rows' bounds on C du (C = J_g M's rows in du) */
    double *Z;  /* work, NX x nu */
    double *LT, *A_v, *f_v;  /* swmrctl_factor's: nu x nu (L'), (nb + ng) x nu, nu */
} condense_data;

int swmrctl_condense(condense_data *d) {
    const int N = d->N, nu = NU * N, ng = d->ng;
    double *M = d->M, *m = d->m, *H = d->H, *f = d->f, *Z = d->Z;
    double z[NX], t[NX];
    /* forward: G_{j+1} = A_j G_j + [0 B_j 0], c_{j+1} = A_j c_j - h_{j+1} */
    memset(M, 0, sizeof(double) * NX * (N + 1) * nu);
    for (int a = 0; a < NX; ++a) m[a] = -d->h[a];
    for (int j = 0; j < N; ++j) {
        const double *A = d->A + NX * NX * j, *B = d->B + NX * NU * j;
        const double *G = M + NX * nu * j, *c = m + NX * j;
        double *Gn = M + NX * nu * (j + 1), *cn = m + NX * (j + 1);
        const int cols = NU * j;
        for (int a = 0; a < NX; ++a) {
            double *row = Gn + nu * a;
            double s = -d->h[NX * (j + 1) + a];
            for (int b = 0; b < NX; ++b) {
                const double Aab = A[NX * a + b];
                const double *Grow = G + nu * b;
                for (int k = 0; k < cols; ++k) row[k] += Aab * Grow[k];
                s += Aab * c[b];
            }
            for (int k = 0; k < NU; ++k) row[cols + k] = B[NU * a + k];
            cn[a] = s;
        }
    }
    for (int k = 0; k < nu; ++k) m[NX * (N + 1) + k] = 0.0;
    /* backward: Z = Qxx_N G_N, z = Qxx_N c_N + qx_N */
    {
        const double *Q = d->Qxx + NX * NX * N, *G = M + NX * nu * N, *c = m + NX * N;
        for (int a = 0; a < NX; ++a) {
            double *row = Z + nu * a;
            double s = d->qx[NX * N + a];
            memset(row, 0, sizeof(double) * nu);
            for (int b = 0; b < NX; ++b) {
                const double Qab = Q[NX * a + b];
                const double *Grow = G + nu * b;
                for (int k = 0; k < nu; ++k) row[k] += Qab * Grow[k];
                s += Qab * c[b];
            }
            z[a] = s;
        }
    }
    for (int j = N - 1; j >= 0; --j) {
        const double *A = d->A + NX * NX * j, *B = d->B + NX * NU * j;
        const double *Qxx = d->Qxx + NX * NX * j, *Qux = d->Qux + NU * NX * j, *Quu = d->Quu + NU * NU * j;
        const double *G = M + NX * nu * j, *c = m + NX * j;
        const int cols = NU * j, width = NU * (j + 1);  /* G_j's nonzero columns; block row j's lower part */
        for (int a = 0; a < NU; ++a) {
            double *row = H + nu * (NU * j + a);
            double s = d->qu[NU * j + a];
            for (int k = 0; k < width; ++k) row[k] = 0.0;
            for (int b = 0; b < NX; ++b) {
                const double Bba = B[NU * b + a], Qab = Qux[NX * a + b];
                const double *Zrow = Z + nu * b, *Grow = G + nu * b;
                for (int k = 0; k < width; ++k) row[k] += Bba * Zrow[k];
                for (int k = 0; k < cols; ++k) row[k] += Qab * Grow[k];
                s += Bba * z[b] + Qab * c[b];
            }
            for (int k = 0; k < NU; ++k) row[cols + k] += Quu[NU * a + k];
            f[NU * j + a] = 2.0 * s;
        }
        /* Z = Qxx_j G_j + A_j' Z (only its first NU j columns are read from here on), z likewise */
        for (int a = 0; a < NX; ++a) {
            double s = d->qx[NX * j + a];
            for (int b = 0; b < NX; ++b) s += Qxx[NX * a + b] * c[b] + A[NX * b + a] * z[b];
            t[a] = s;
        }
        memcpy(z, t, sizeof z);
        if (cols == 0) continue;
        double Zn[NX * NU * 64];  /* a column strip at a time keeps the update in place */
        for (int k0 = 0; k0 < cols; k0 += NU * 64) {
            const int w = cols - k0 < NU * 64 ? cols - k0 : NU * 64;
            for (int a = 0; a < NX; ++a) {
                double *out = Zn + w * a;
                for (int k = 0; k < w; ++k) out[k] = 0.0;
                for (int b = 0; b < NX; ++b) {
                    const double Qab = Qxx[NX * a + b], Aba = A[NX * b + a];
                    const double *Grow = G + nu * b + k0, *Zrow = Z + nu * b + k0;
                    for (int k = 0; k < w; ++k) out[k] += Qab * Grow[k] + Aba * Zrow[k];
                }
            }
            for (int a = 0; a < NX; ++a) memcpy(Z + nu * a + k0, Zn + w * a, sizeof(double) * w);
        }
    }
    /* H = 2 (lower triangle), mirrored */
    for (int r = 0; r < nu; ++r) {
        for (int k = 0; k < r; ++k) {
            const double v = 2.0 * H[nu * r + k];
            H[nu * r + k] = v;
            H[nu * k + r] = v;
        }
        H[nu * r + r] *= 2.0;
    }
    /* the rows' bounds: C_r du + g_hat_r, g_hat_r = g_r + Gx_r c_n (C_r = Gx_r G_n + Gu_r E_n: swmrctl_factor's) */
    for (int r = 0; r < ng; ++r) {
        const int n = d->row_node[r];
        const double *Gx = d->Gx + NX * r, *c = m + NX * n;
        double s = d->g[r];
        for (int b = 0; b < NX; ++b) s += Gx[b] * c[b];
        d->lower[nu + r] = d->lbg[r] - s;
        d->upper[nu + r] = d->ubg[r] - s;
    }
    for (int k = 0; k < nu; ++k) {
        d->lower[k] = d->lbu[k] - d->u_bar[k];
        d->upper[k] = d->ubu[k] - d->u_bar[k];
    }
    return 0;
}

/* The QP in v = L du, with H = L'L (L lower triangular, factored from the last variable on): its
 * Hessian is the identity, which DAQP takes as it is, with no factorisation or row transform of its own.
 * With X = L^-1 (lower triangular: row i has support [0, i]) and Y_j = G_j X (the state rows in v,
 * Y_{j+1} = A_j Y_j + B_j X_{[NU j, NU j + NU)}, support [0, NU j) like G_j), each inequality row
 * Gx_r G_n + Gu_r E_n becomes Gx_r Y_n + Gu_r X_{[NU n, NU n + NU)}: NX + NU axpys of its support, instead of a
 * triangular solve of it. Writes LT (L transposed), A_v (the rows of X at `box`, then the inequality rows in v),
 * f_v = X'f, and M in v: delta w = M v + m (the state rows Y_j over G_j, the input rows X).
 * Returns 0, or 1 where H is not positive definite. */

/* sum_{i in [lo, hi)} x_i y_i with four partial sums: the chain of dependent additions, not the
 * multiplications, bounds a dot product's speed */
static inline double dot(const double *x, const double *y, int lo, int hi) {
    double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
    int i = lo;
    for (; i + 4 <= hi; i += 4) {
        s0 += x[i] * y[i];
        s1 += x[i + 1] * y[i + 1];
        s2 += x[i + 2] * y[i + 2];
        s3 += x[i + 3] * y[i + 3];
    }
    for (; i < hi; ++i) s0 += x[i] * y[i];
    return (s0 + s1) + (s2 + s3);
}

/* y[0, n) += a x[0, n) */
static inline void axpy(double *restrict y, double a, const double *restrict x, int n) {
    for (int k = 0; k < n; ++k) y[k] += a * x[k];
}

int swmrctl_factor(condense_data *d) {
    const int N = d->N, nu = NU * N, ng = d->ng, nb = d->nb;
    const double *H = d->H;
    double *LT = d->LT, *M = d->M;
    double *X = M + NX * (N + 1) * nu;  /* the input rows of M: du = X v */
    /* H = L'L from the last variable on: L_jj^2 = H_jj - sum_{k>j} L_kj^2, and for i < j,
       L_ji = (H_ji - sum_{k>j} L_kj L_ki) / L_jj; LT holds L' (LT_ij = L_ji), row j of L' is column j of L */
    for (int j = nu - 1; j >= 0; --j) {
        double *Lj = LT + nu * j;  /* Lj[k] = L_kj for k >= j */
        const double s = H[nu * j + j] - dot(Lj, Lj, j + 1, nu);
        if (!(s > 0.0)) return 1;
        const double Ljj = __builtin_sqrt(s);
        Lj[j] = Ljj;
        for (int i = 0; i < j; ++i) {
            double *Li = LT + nu * i;  /* Li[k] = L_ki */
            Li[j] = (H[nu * j + i] - dot(Lj, Li, j + 1, nu)) / Ljj;
        }
    }
    /* X = L^-1 row by row, from L X = I: X_i = (e_i - sum_{j<i} L_ij X_j) / L_ii, L_ij = LT_ji */
    for (int i = 0; i < nu; ++i) {
        double *Xi = X + nu * i;
        memset(Xi, 0, sizeof(double) * nu);
        for (int j = 0; j < i; ++j) axpy(Xi, -LT[nu * j + i], X + nu * j, j + 1);
        Xi[i] += 1.0;
        const double inv = 1.0 / LT[nu * i + i];
        for (int k = 0; k <= i; ++k) Xi[k] *= inv;
    }
    /* Y_{j+1} = A_j Y_j + B_j X_{[NU j, NU j + NU)}, over G_{j+1} (Y_0 = G_0 = 0); G_{j+1}'s columns from
       NU (j + 1) on are zero, and stay so */
    for (int j = 0; j < N; ++j) {
        const double *A = d->A + NX * NX * j, *B = d->B + NX * NU * j, *Y = M + NX * nu * j;
        double *Yn = M + NX * nu * (j + 1);
        const int cols = NU * j;
        for (int a = 0; a < NX; ++a) {
            double *row = Yn + nu * a;
            memset(row, 0, sizeof(double) * (cols + NU));
            for (int b = 0; b < NX; ++b) axpy(row, A[NX * a + b], Y + nu * b, cols);
            for (int k = 0; k < NU; ++k) axpy(row, B[NU * a + k], X + nu * (cols + k), cols + k + 1);
        }
    }
    double *A_v = d->A_v;
    for (int b = 0; b < nb; ++b) memcpy(A_v + nu * b, X + nu * d->box[b], sizeof(double) * nu);
    for (int r = 0; r < ng; ++r) {
        const int n = d->row_node[r], cols = NU * n;
        const double *Gx = d->Gx + NX * r, *Y = M + NX * nu * n;
        double *row = A_v + nu * (nb + r);
        memset(row, 0, sizeof(double) * nu);
        for (int b = 0; b < NX; ++b) axpy(row, Gx[b], Y + nu * b, cols);
        if (n < N)
            for (int k = 0; k < NU; ++k) axpy(row, d->Gu[NU * r + k], X + nu * (cols + k), cols + k + 1);
    }
    double *f_v = d->f_v;
    memset(f_v, 0, sizeof(double) * nu);
    for (int i = 0; i < nu; ++i) axpy(f_v, d->f[i], X + nu * i, i + 1);
    return 0;
}
