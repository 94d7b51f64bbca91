// A prototype FreeFEM solver for benchmarks/factorization.py: Debian's sequential MUMPS with the
// ordering a script chooses, which the MUMPS_seq plugin cannot (it fixes ICNTL(7) = 7). It registers
// the solver "MUMPSORDER"; `set(A, solver = "MUMPSORDER", lparams = [o])` orders with ICNTL(7) = o
// (0 AMD, 2 AMF, 3 SCOTCH, 4 PORD, 6 QAMD, 7 MUMPS's choice, as without lparams). Every other option is
// the one MUMPS_seq leaves, so that the two differ only in the ordering. Not part of fsi: built and
// loaded by the benchmark only (it needs libfreefem++-dev and libmumps-headers-dev).
#include "ff++.hpp"
#include "dmumps_c.h"

namespace {

class MumpsOrder : public VirtualSolver<int, double> {
 public:
  static const int orTypeSol;
  HashMatrix<int, double> &A;
  DMUMPS_STRUC_C id;
  std::vector<int> rows, cols;
  int ordering;

  MumpsOrder(HashMatrix<int, double> &AA, const Data_Sparse_Solver &ds, Stack)
      : A(AA), ordering(ds.lparams.N() > 0 ? (int)ds.lparams[0] : 7) {
    std::memset(&id, 0, sizeof id);
    id.par = 1;
    id.sym = 0;
    id.comm_fortran = -987654;  // MUMPS's USE_COMM_WORLD, a sequential build's only communicator
    run(-1, "init");
  }
  ~MumpsOrder() { run(-2, "end"); }

  void run(int job, const char *what) {
    id.job = job;
    id.icntl[0] = id.icntl[1] = id.icntl[2] = -1;  // no output
    id.icntl[3] = 0;
    dmumps_c(&id);
    if (id.info[0] < 0) {
      std::cerr << "MUMPSORDER " << what << ": INFO(1) = " << id.info[0] << ", INFO(2) = " << id.info[1] << std::endl;
      ErrorExec("MUMPSORDER", id.info[0]);
    }
  }

  void fac_init() {
    ffassert(A.n == A.m && !A.half);
    A.CSR();
    rows.resize(A.nnz);
    cols.resize(A.nnz);
    for (int i = 0; i < A.n; ++i)
      for (int k = A.p[i]; k < A.p[i + 1]; ++k) {
        rows[k] = i + 1;
        cols[k] = A.j[k] + 1;
      }
    id.n = A.n;
    id.nnz = A.nnz;
    id.irn = rows.data();
    id.jcn = cols.data();
    id.a = A.aij;
    id.icntl[4] = 0;             // ICNTL(5): assembled matrix
    id.icntl[6] = ordering;      // ICNTL(7)
    id.icntl[8] = 1;             // ICNTL(9): A x = b
    id.icntl[17] = 0;            // ICNTL(18): the matrix on the host
  }
  void fac_symbolic() { run(1, "analysis"); }
  void fac_numeric() {
    id.a = A.aij;
    run(2, "factorization");
  }
  void dosolver(double *x, double *b, int N, int trans) {
    std::copy(b, b + (size_t)N * id.n, x);
    id.icntl[8] = trans == 0;
    id.nrhs = N;
    id.lrhs = id.n;
    id.rhs = x;
    run(3, "solve");
  }
};

const int MumpsOrder::orTypeSol = 1 | 32;  // nonsymmetric, sequential

// registered beside the others, not made the default solver
void Load_Init() { addsolver<MumpsOrder>("MUMPSORDER", 10); }

}  // namespace

LOADFUNC(Load_Init)
