/* Times Debian's sequential MUMPS (the library FreeFEM's MUMPS_seq plugin calls) on a matrix fsi
 * assembled, with the options the plugin does not let a script choose. benchmarks/factorization.py
 * builds and runs it; it needs the MUMPS headers (Debian: libmumps-headers-dev).
 *
 *   mumps_options A0 b0 A1 b1 OUT ICNTL7 ICNTL6 ICNTL8
 *
 * A0, A1: the triplets (rows, columns, values, 0-based, as FreeFEM's [I, J, C] = A) of two matrices
 * of the same pattern, each written by FreeFEM's bfstream as three arrays (a 64-bit length, then
 * doubles); b0, b1 their right-hand sides. It analyses A0 (JOB 1), factorizes it (JOB 2) and solves
 * (JOB 3); then, keeping A0's analysis, factorizes A1's values (JOB 2) and solves. It prints one line
 *   TIMES analysis A factorization B solve C refactorization D resolve E
 * and writes both solutions to OUT.0 and OUT.1 (bfstream layout) for the caller to compare.
 * Every other ICNTL is what the plugin leaves: MUMPS's defaults, ICNTL(5) = 0, ICNTL(9) = 1,
 * ICNTL(18) = 0, no printing. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "dmumps_c.h"

#define ICNTL(i) id.icntl[(i) - 1]

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

static double *read_array(FILE *f, long long *n) {
    if (fread(n, sizeof *n, 1, f) != 1 || *n < 0) return NULL;
    double *a = malloc((size_t)(*n ? *n : 1) * sizeof *a);
    if (!a || fread(a, sizeof *a, (size_t)*n, f) != (size_t)*n) return NULL;
    return a;
}

static void die(const char *what) {
    fprintf(stderr, "mumps_options: %s\n", what);
    exit(2);
}

/* the triplets of a matrix, 1-based for MUMPS */
static void read_matrix(const char *path, MUMPS_INT **irn, MUMPS_INT **jcn, double **a, long long *nnz,
                        MUMPS_INT *n) {
    FILE *f = fopen(path, "rb");
    if (!f) die(path);
    long long ni, nj, nc;
    double *i = read_array(f, &ni), *j = read_array(f, &nj);
    *a = read_array(f, &nc);
    fclose(f);
    if (!i || !j || !*a || ni != nj || ni != nc) die("bad matrix file");
    *irn = malloc(ni * sizeof **irn);
    *jcn = malloc(ni * sizeof **jcn);
    *n = 0;
    for (long long k = 0; k < ni; k++) {
        (*irn)[k] = (MUMPS_INT)i[k] + 1;
        (*jcn)[k] = (MUMPS_INT)j[k] + 1;
        if ((*irn)[k] > *n) *n = (*irn)[k];
        if ((*jcn)[k] > *n) *n = (*jcn)[k];
    }
    *nnz = ni;
    free(i);
    free(j);
}

static void write_array(const char *path, const double *x, long long n) {
    FILE *f = fopen(path, "wb");
    if (!f || fwrite(&n, sizeof n, 1, f) != 1 || fwrite(x, sizeof *x, (size_t)n, f) != (size_t)n) die(path);
    fclose(f);
}

static void call(DMUMPS_STRUC_C *id, int job, const char *what) {
    id->job = job;
    dmumps_c(id);
    if (id->info[0] < 0) {
        fprintf(stderr, "mumps_options: %s failed, INFO(1) = %d, INFO(2) = %d\n", what, id->info[0], id->info[1]);
        exit(3);
    }
}

int main(int argc, char **argv) {
    if (argc != 9) die("usage: mumps_options A0 b0 A1 b1 OUT ICNTL7 ICNTL6 ICNTL8");
    MUMPS_INT *irn0, *jcn0, *irn1, *jcn1, n0, n1;
    double *a0, *a1;
    long long nnz0, nnz1, nb0, nb1;
    read_matrix(argv[1], &irn0, &jcn0, &a0, &nnz0, &n0);
    read_matrix(argv[3], &irn1, &jcn1, &a1, &nnz1, &n1);
    FILE *f = fopen(argv[2], "rb");
    double *b0 = f ? read_array(f, &nb0) : NULL;
    if (f) fclose(f);
    f = fopen(argv[4], "rb");
    double *b1 = f ? read_array(f, &nb1) : NULL;
    if (f) fclose(f);
    if (!b0 || !b1 || nb0 != n0 || nb1 != n1 || n0 != n1 || nnz0 != nnz1) die("the two systems differ in size");
    for (long long k = 0; k < nnz0; k++)
        if (irn0[k] != irn1[k] || jcn0[k] != jcn1[k]) die("the two matrices differ in pattern");

    DMUMPS_STRUC_C id;
    memset(&id, 0, sizeof id);
    id.par = 1;
    id.sym = 0;
    id.comm_fortran = -987654; /* USE_COMM_WORLD, as the plugin */
    call(&id, -1, "init");
    ICNTL(1) = ICNTL(2) = ICNTL(3) = -1;
    ICNTL(4) = 0;
    ICNTL(5) = 0;
    ICNTL(7) = atoi(argv[6]);
    ICNTL(6) = atoi(argv[7]);
    ICNTL(8) = atoi(argv[8]);
    ICNTL(9) = 1;
    ICNTL(18) = 0;
    id.n = n0;
    id.nnz = nnz0;
    id.irn = irn0;
    id.jcn = jcn0;
    id.a = a0;

    double t = now();
    call(&id, 1, "analysis");
    double tAna = now() - t;
    t = now();
    call(&id, 2, "factorization");
    double tFac = now() - t;
    double *x = malloc(n0 * sizeof *x);
    memcpy(x, b0, n0 * sizeof *x);
    id.rhs = x;
    id.nrhs = 1;
    id.lrhs = n0;
    t = now();
    call(&id, 3, "solve");
    double tSolve = now() - t;
    char out[4096];
    snprintf(out, sizeof out, "%s.0", argv[5]);
    write_array(out, x, n0);
    int ordering = id.infog[6]; /* INFOG(7): the ordering the analysis used */

    /* the same pattern, new values: the analysis kept (what a resident process could do when chi changes) */
    id.a = a1;
    t = now();
    call(&id, 2, "refactorization");
    double tRefac = now() - t;
    memcpy(x, b1, n0 * sizeof *x);
    t = now();
    call(&id, 3, "resolve");
    double tResolve = now() - t;
    snprintf(out, sizeof out, "%s.1", argv[5]);
    write_array(out, x, n0);

    printf("TIMES analysis %.6f factorization %.6f solve %.6f refactorization %.6f resolve %.6f used %d\n",
           tAna, tFac, tSolve, tRefac, tResolve, ordering);
    call(&id, -2, "end");
    return 0;
}
