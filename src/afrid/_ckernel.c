/* The network simulation kernel of afrid.simulate in C: one path over a whole record.
 *
 * The arithmetic of afrid/_kernels.py::path_recursion (numba), which is the fallback when
 * this extension is not built; see that function and docs/dependencies.md. A compiled
 * extension loads in about a millisecond, where numba's first call costs 0.5-1 s a process
 * (its import, its type registries and scipy.linalg, which it imports to look for BLAS).
 *
 * Arrays arrive through the buffer protocol (C-contiguous float64), so no numpy headers are
 * needed to build. The loops are written to vectorise; the hot function is compiled twice,
 * for AVX2 + FMA and for the baseline, and chosen once at import by the CPU's features.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <string.h>

#define BLOCK 256

static const double LOG2E = 1.4426950408889634;
static const double LN2_HI = 6.93147180369123816490e-01;
static const double LN2_LO = 1.90821492927058770002e-10;
static const double SHIFT = 6755399441055744.0; /* 1.5 * 2**52 */
static const double FLOOR_X = -700.0;

/* exp(x) for x <= 0: 2**k exp(r), k = round(x / ln 2) by the 1.5 * 2**52 shift, exp(r) by
 * its Taylor series to r**13 / 13! in Estrin's scheme (within 2 ulp of libm on [-700, 0]). */
static inline __attribute__((always_inline)) void
exp_block(const double *restrict x, double *restrict out, double *restrict scale,
          Py_ssize_t m)
{
    int64_t shift_bits;
    memcpy(&shift_bits, &SHIFT, sizeof shift_bits);
    for (Py_ssize_t i = 0; i < m; i++) {
        double v = x[i] > FLOOR_X ? x[i] : FLOOR_X;
        double t = v * LOG2E + SHIFT;
        double k = t - SHIFT;
        double r = (v - k * LN2_HI) - k * LN2_LO;
        double r2 = r * r;
        double r4 = r2 * r2;
        double s0 = (1.0 + r) + (0.5 + r * (1.0 / 6.0)) * r2;
        double s1 = (1.0 / 24.0 + r * (1.0 / 120.0)) + (1.0 / 720.0 + r * (1.0 / 5040.0)) * r2;
        double s2 = (1.0 / 40320.0 + r * (1.0 / 362880.0))
                    + (1.0 / 3628800.0 + r * (1.0 / 39916800.0)) * r2;
        double s3 = 1.0 / 479001600.0 + r * (1.0 / 6227020800.0);
        out[i] = (s0 + s1 * r4) + (s2 + s3 * r4) * (r4 * r4);
        scale[i] = t;
    }
    for (Py_ssize_t i = 0; i < m; i++) {
        int64_t b;
        memcpy(&b, &scale[i], sizeof b);
        b = (b - shift_bits + 1023) << 52;
        memcpy(&scale[i], &b, sizeof b);
    }
    for (Py_ssize_t i = 0; i < m; i++)
        out[i] *= scale[i];
}

typedef struct {
    const double *ne, *trd, *u, *cn, *isn, *ct, *isa, *isb, *theta;
    double *y;
    Py_ssize_t n, nm, npar, ny;
    double *lw, *w, *P, *top, *scale; /* scratch */
} Job;

static inline __attribute__((always_inline)) void
run_job(const Job *job)
{
    const Py_ssize_t n = job->n, nm = job->nm, npar = job->npar, ny = job->ny;
    const Py_ssize_t nb = npar - 2 - ny;
    const double *ne = job->ne, *trd = job->trd, *u = job->u, *theta = job->theta;
    double *restrict y = job->y;
    double *restrict lw = job->lw, *restrict w = job->w, *restrict P = job->P;
    double *restrict top = job->top;
    const double u0 = u[0];
    double y0 = 0.0;
    for (Py_ssize_t k0 = 0; k0 < n; k0 += BLOCK) {
        const Py_ssize_t m = n - k0 < BLOCK ? n - k0 : BLOCK;
        for (Py_ssize_t h = 0; h < nm; h++) {
            const double c_ne = job->cn[h], s_ne = job->isn[h], c_tr = job->ct[h];
            const double s_up = job->isa[h], s_dn = job->isb[h];
            double *restrict row = lw + h * BLOCK;
            for (Py_ssize_t r = 0; r < m; r++) {
                double dt = trd[k0 + r] - c_tr;
                double x = (ne[k0 + r] - c_ne) * s_ne;
                double up = (dt > 0.0 ? dt : 0.0) * s_up;
                double dn = (dt < 0.0 ? dt : 0.0) * s_dn;
                row[r] = -(x * x + up * up + dn * dn);
            }
        }
        for (Py_ssize_t r = 0; r < m; r++)
            top[r] = lw[r];
        for (Py_ssize_t h = 1; h < nm; h++)
            for (Py_ssize_t r = 0; r < m; r++)
                top[r] = top[r] > lw[h * BLOCK + r] ? top[r] : lw[h * BLOCK + r];
        for (Py_ssize_t h = 0; h < nm; h++) {
            for (Py_ssize_t r = 0; r < m; r++)
                lw[h * BLOCK + r] -= top[r];
            exp_block(lw + h * BLOCK, w + h * BLOCK, job->scale, m);
        }
        /* P[j] = sum_h theta[h, j] w[h], three models a pass */
        for (Py_ssize_t j = 0; j < npar; j++) {
            double *restrict Pj = P + j * BLOCK;
            for (Py_ssize_t r = 0; r < m; r++)
                Pj[r] = 0.0;
            Py_ssize_t h = 0;
            for (; h + 3 <= nm; h += 3) {
                const double t0 = theta[h * npar + j], t1 = theta[(h + 1) * npar + j];
                const double t2 = theta[(h + 2) * npar + j];
                const double *w0 = w + h * BLOCK, *w1 = w0 + BLOCK, *w2 = w1 + BLOCK;
                for (Py_ssize_t r = 0; r < m; r++)
                    Pj[r] += t0 * w0[r] + t1 * w1[r] + t2 * w2[r];
            }
            for (; h < nm; h++) {
                const double t0 = theta[h * npar + j];
                const double *w0 = w + h * BLOCK;
                for (Py_ssize_t r = 0; r < m; r++)
                    Pj[r] += t0 * w0[r];
            }
        }
        if (k0 == 0) {
            const double total = P[(npar - 1) * BLOCK];
            double sa = 0.0, sb = 0.0;
            for (Py_ssize_t i = 0; i < ny; i++)
                sa += P[(1 + i) * BLOCK] / total;
            for (Py_ssize_t i = 0; i < nb; i++)
                sb += P[(1 + ny + i) * BLOCK] / total;
            y0 = (sb * u0 + P[0] / total) / (1.0 + sa);
        }
        for (Py_ssize_t r = 0; r < m; r++) {
            const Py_ssize_t k = k0 + r;
            const double inv = 1.0 / P[(npar - 1) * BLOCK + r];
            double acc = P[r];
            for (Py_ssize_t i = 0; i < nb; i++) {
                const Py_ssize_t j = k - 1 - i;
                acc += P[(1 + ny + i) * BLOCK + r] * (j >= 0 ? u[j] : u0);
            }
            for (Py_ssize_t i = ny - 1; i > 0; i--) {
                const Py_ssize_t j = k - 1 - i;
                acc -= P[(1 + i) * BLOCK + r] * (j >= 0 ? y[j] : y0);
            }
            y[k] = (acc - P[BLOCK + r] * (k >= 1 ? y[k - 1] : y0)) * inv;
        }
    }
}

__attribute__((target("avx2,fma"))) static void run_avx2(const Job *job) { run_job(job); }
static void run_base(const Job *job) { run_job(job); }
static void (*run)(const Job *) = run_base;

static int
get(PyObject *obj, Py_buffer *view, int writable, const char *name)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) < 0)
        return -1;
    if (view->itemsize != 8 || view->format == NULL || strcmp(view->format, "d") != 0) {
        PyErr_Format(PyExc_TypeError, "%s must be a C-contiguous float64 array", name);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

static PyObject *
path_recursion(PyObject *self, PyObject *args)
{
    static const char *names[] = {"ne", "trd", "u", "cn", "isn", "ct", "isa", "isb", "theta",
                                  "y"};
    PyObject *obj[10];
    Py_ssize_t ny;
    Py_buffer b[10];
    int got = 0;
    PyObject *result = NULL;
    if (!PyArg_ParseTuple(args, "OOOOOOOOOnO", &obj[0], &obj[1], &obj[2], &obj[3], &obj[4],
                          &obj[5], &obj[6], &obj[7], &obj[8], &ny, &obj[9]))
        return NULL;
    for (; got < 10; got++)
        if (get(obj[got], &b[got], got == 9, names[got]) < 0)
            goto done;
    Job job = {0};
    job.n = b[2].len / 8;
    job.nm = b[3].len / 8;
    job.npar = job.nm ? b[8].len / 8 / job.nm : 0;
    job.ny = ny;
    if (b[0].len / 8 != job.n || b[1].len / 8 != job.n || b[9].len / 8 != job.n ||
        job.npar < ny + 2 || ny < 1) {
        PyErr_SetString(PyExc_ValueError, "path_recursion: inconsistent array sizes");
        goto done;
    }
    if (job.n == 0) {
        result = Py_NewRef(Py_None);
        goto done;
    }
    double *scratch = PyMem_RawMalloc(sizeof(double) * BLOCK * (2 * job.nm + job.npar + 2));
    if (scratch == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    job.ne = b[0].buf; job.trd = b[1].buf; job.u = b[2].buf; job.cn = b[3].buf;
    job.isn = b[4].buf; job.ct = b[5].buf; job.isa = b[6].buf; job.isb = b[7].buf;
    job.theta = b[8].buf; job.y = b[9].buf;
    job.lw = scratch;
    job.w = job.lw + BLOCK * job.nm;
    job.P = job.w + BLOCK * job.nm;
    job.top = job.P + BLOCK * job.npar;
    job.scale = job.top + BLOCK;
    Py_BEGIN_ALLOW_THREADS
    run(&job);
    Py_END_ALLOW_THREADS
    PyMem_RawFree(scratch);
    result = Py_NewRef(Py_None);
done:
    for (int i = 0; i < got; i++)
        PyBuffer_Release(&b[i]);
    return result;
}

static PyMethodDef methods[] = {
    {"path_recursion", path_recursion, METH_VARARGS,
     "path_recursion(ne, trd, u, cn, isn, ct, isa, isb, theta, ny, y): simulate one path "
     "into y (see afrid._kernels.path_recursion); releases the GIL."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_ckernel",
    "The compiled network simulation kernel (C twin of afrid._kernels).", -1, methods,
};

PyMODINIT_FUNC
PyInit__ckernel(void)
{
    __builtin_cpu_init();
    if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma"))
        run = run_avx2;
    PyObject *m = PyModule_Create(&module);
    if (m != NULL && PyModule_AddStringConstant(m, "ISA", run == run_avx2 ? "avx2+fma" : "base") < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
