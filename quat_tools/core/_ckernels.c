/*
 * The compiled backend's kernels: one plain loop over the rows each (quat_tools/core/
 * _compiled.py loads this library with ctypes and documents what each promises).
 *
 * Each kernel does, row by row, the operations of its numpy path in the same order, so
 * that the results are the same bits: built with -ffp-contract=off (no fused multiply-add,
 * which numpy's ufuncs do not use either) and without -ffast-math. Rows are C-contiguous
 * float64, (n, 4) quaternions (w, x, y, z), (n, 3) vectors, (n, 9) matrices row-major.
 * A kernel returns -1, or the first row it cannot take (the caller then runs the numpy
 * path, which validates and explains).
 */

#include <Python.h>
#include <math.h>

/* q / |q|, the squares summed as numpy's einsum sums four: (w^2 + y^2) + (x^2 + z^2) */
static int unit_row(const double *q, double low, double high, double *u) {
    double w = q[0], x = q[1], y = q[2], z = q[3];
    double n2 = (w * w + y * y) + (x * x + z * z);
    if (!(n2 > low && n2 < high)) return 0;
    double n = sqrt(n2);
    u[0] = w / n; u[1] = x / n; u[2] = y / n; u[3] = z / n;
    return 1;
}

long qt_unit(const double *q, long n, double low, double high, double *out) {
    for (long k = 0; k < n; k++)
        if (!unit_row(q + 4 * k, low, high, out + 4 * k)) return k;
    return -1;
}

/* _kernels.rotation_matrix */
long qt_matrix(const double *q, long n, int normalize, double low, double high, double *out) {
    for (long k = 0; k < n; k++) {
        double u[4];
        const double *p = q + 4 * k;
        if (normalize) {
            if (!unit_row(p, low, high, u)) return k;
            p = u;
        }
        double w = p[0], x = p[1], y = p[2], z = p[3];
        double xx = x * x, yy = y * y, zz = z * z;
        double xy = x * y, xz = x * z, yz = y * z;
        double wx = w * x, wy = w * y, wz = w * z;
        double *o = out + 9 * k;
        o[0] = 1.0 - 2.0 * (yy + zz); o[1] = 2.0 * (xy - wz); o[2] = 2.0 * (xz + wy);
        o[3] = 2.0 * (xy + wz); o[4] = 1.0 - 2.0 * (xx + zz); o[5] = 2.0 * (yz - wx);
        o[6] = 2.0 * (xz - wy); o[7] = 2.0 * (yz + wx); o[8] = 1.0 - 2.0 * (xx + yy);
    }
    return -1;
}

/* _kernels.rotate_vector: v + w t + e x t, t = 2 (e x v) */
long qt_rotated(const double *q, const double *v, long n, int normalize, double low,
                double high, double *out) {
    for (long k = 0; k < n; k++) {
        double u[4];
        const double *p = q + 4 * k;
        if (normalize) {
            if (!unit_row(p, low, high, u)) return k;
            p = u;
        }
        double w = p[0], x = p[1], y = p[2], z = p[3];
        double vx = v[3 * k], vy = v[3 * k + 1], vz = v[3 * k + 2];
        double tx = 2.0 * (y * vz - z * vy);
        double ty = 2.0 * (z * vx - x * vz);
        double tz = 2.0 * (x * vy - y * vx);
        double *o = out + 3 * k;
        o[0] = vx + w * tx + (y * tz - z * ty);
        o[1] = vy + w * ty + (z * tx - x * tz);
        o[2] = vz + w * tz + (x * ty - y * tx);
    }
    return -1;
}

/* make_continuous: the dot with the row before ((ww + xx) + yy) + zz decides; a row is
 * negated against the sign before where it is below -tie, kept as given at a tie */
long qt_signs(const double *decide, const double *rows, long n, const double *previous,
              int has_previous, double tie, double *out) {
    double sign = 1.0;
    double pw = previous[0], px = previous[1], py = previous[2], pz = previous[3];
    for (long k = 0; k < n; k++) {
        const double *r = decide + 4 * k;
        double w = r[0], x = r[1], y = r[2], z = r[3];
        double d;
        if (k == 0) {
            d = has_previous ? w * pw + x * px + y * py + z * pz : 0.0;
        } else {
            d = w * pw;
            d += x * px;
            d += y * py;
            d += z * pz;
        }
        if (fabs(d) <= tie) sign = 1.0;
        else if (d < -tie) sign = -sign;
        pw = w; px = x; py = y; pz = z;
        const double *g = rows + 4 * k;
        double *o = out + 4 * k;
        o[0] = g[0] * sign; o[1] = g[1] * sign; o[2] = g[2] * sign; o[3] = g[3] * sign;
    }
    return -1;
}

/* the Hamilton product p q (_kernels.hamilton) */
#define HAMILTON(p0, p1, p2, p3, q0, q1, q2, q3, w, x, y, z) \
    w = p0 * q0 - p1 * q1 - p2 * q2 - p3 * q3;              \
    x = p0 * q1 + p1 * q0 + p2 * q3 - p3 * q2;              \
    y = p0 * q2 - p1 * q3 + p2 * q0 + p3 * q1;              \
    z = p0 * q3 + p1 * q2 - p2 * q1 + p3 * q0;

/* AttitudeTracker._emit row by row: an attitude taken as it is, an increment composed
 * (body: q d, base: d q) and normalized; flipped where its dot with the output before is
 * below -tie (the dot taken for an attitude, or an increment with w < 0) */
long qt_chain(const double *rows, const unsigned char *absolute, long n, const double *start,
              int body, double tie, double low, double high, double *out) {
    double a = start[0], b = start[1], c = start[2], d = start[3];
    for (long k = 0; k < n; k++) {
        const double *r = rows + 4 * k;
        double w, x, y, z;
        int check;
        if (absolute[k]) {
            w = r[0]; x = r[1]; y = r[2]; z = r[3];
            check = 1;
        } else {
            double e = r[0], f = r[1], g = r[2], h = r[3];
            if (body) {
                HAMILTON(a, b, c, d, e, f, g, h, w, x, y, z)
            } else {
                HAMILTON(e, f, g, h, a, b, c, d, w, x, y, z)
            }
            double n2 = w * w + x * x + y * y + z * z;
            if (!(n2 > low && n2 < high)) return k;
            double nn = sqrt(n2);
            w = w / nn; x = x / nn; y = y / nn; z = z / nn;
            check = e < 0.0;
        }
        if (check && w * a + x * b + y * c + z * d < -tie) {
            w = -w; x = -x; y = -y; z = -z;
        }
        double *o = out + 4 * k;
        o[0] = w; o[1] = x; o[2] = y; o[3] = z;
        a = w; b = x; c = y; d = z;
    }
    return -1;
}

/* compose: the products in sequence, normalized on the way out, compose's sign rule
 * (negated against the sign before where the dot of the normalized product with the one
 * before is below -tie, kept at a tie); rows taken as they are within 1 +- slack */
long qt_compose(const double *rows, long n, const double *start, int body, double slack,
                double tie, double *out) {
    double a = start[0], b = start[1], c = start[2], d = start[3];
    double pw = a, px = b, py = c, pz = d, sign = 1.0;
    double low = 1.0 - slack, high = 1.0 + slack;
    for (long k = 0; k < n; k++) {
        const double *r = rows + 4 * k;
        double e = r[0], f = r[1], g = r[2], h = r[3];
        double m2 = e * e + f * f + g * g + h * h;
        if (!(m2 > low && m2 < high)) return k;
        double w, x, y, z;
        if (body) {
            HAMILTON(a, b, c, d, e, f, g, h, w, x, y, z)
        } else {
            HAMILTON(e, f, g, h, a, b, c, d, w, x, y, z)
        }
        a = w; b = x; c = y; d = z;
        double inv = 1.0 / sqrt(a * a + b * b + c * c + d * d);
        w = a * inv; x = b * inv; y = c * inv; z = d * inv;
        if (w * pw + x * px + y * py + z * pz < -tie) sign = -sign;
        pw = w; px = x; py = y; pz = z;
        double *o = out + 4 * k;
        o[0] = w * sign; o[1] = x * sign; o[2] = y * sign; o[3] = z * sign;
    }
    return -1;
}

/* a module of its own for the build (the kernels are called through ctypes) */
static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_ckernels",
                                    "quat_tools' compiled kernels (see _compiled.py)", -1,
                                    NULL};

PyMODINIT_FUNC PyInit__ckernels(void) { return PyModule_Create(&module); }
