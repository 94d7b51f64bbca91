// fsi's sparse solver for FreeFEM: Debian's sequential MUMPS ordered with AMD (ICNTL(7) = 0).
//
// Why fsi has its own: FreeFEM's MUMPS_seq plugin fixes ICNTL(7) = 7 (MUMPS chooses, which is
// SCOTCH with Debian's library) and reads no parameter a script could pass. On fsi's fluid systems
// SCOTCH's analysis is half of a solve while AMD's costs a fifth of it, for a factorization no
// dearer and the same solution to rounding (docs/performance.md, issue #22, item 2). Every other
// control is the one MUMPS_seq sets, so that the two plugins differ in the ordering alone.
//
// Loading it makes its solver FreeFEM's `sparsesolver` (and the default solver), as loading
// MUMPS_seq does: the scripts load one of the two, never both (templates/_header.edp.j2).
// ./dev.sh builds it into the installation's plugin folder (fsi_cli/freefem.py: fsi_plugin_dir).
#include "ff++.hpp"
#include "dmumps_c.h"

#include <vector>

namespace {

// MUMPS's job codes and its sequential build's only communicator
enum : int { kEnd = -2, kInit = -1, kAnalysis = 1, kFactorization = 2, kSolve = 3 };
constexpr int kCommWorld = -987654;
constexpr int kAmd = 0;
constexpr int kStdout = 6;  // Fortran unit of MUMPS's messages, as MUMPS_seq prints them

class FsiMumps : public VirtualSolver<int, double> {
 public:
  static const int orTypeSol;

  FsiMumps(HashMatrix<int, double> &matrix, const Data_Sparse_Solver &ds, Stack)
      : A(matrix), verb(ds.verb) {
    id = DMUMPS_STRUC_C();
    id.par = 1;          // the host works too: there is no other process
    id.sym = A.half;     // a half-stored matrix is symmetric: MUMPS_seq's reading of it
    id.comm_fortran = kCommWorld;
    call(kInit, "init");
  }

  ~FsiMumps() {
    id.job = kEnd;
    controls();
    dmumps_c(&id);
  }

  // FreeFEM's VirtualSolver steps: the pattern and values handed over, analysis, factorization
  void fac_init() {
    ffassert(A.n == A.m && A.half == (id.sym != 0));
    A.CSR();
    rows.resize(A.nnz);
    cols.resize(A.nnz);
    values.assign(A.aij, A.aij + A.nnz);
    for (int i = 0; i < A.n; ++i)
      for (int k = A.p[i]; k < A.p[i + 1]; ++k) {
        rows[k] = i + 1;  // MUMPS counts from one
        cols[k] = A.j[k] + 1;
      }
    id.n = A.n;
    id.nnz = A.nnz;
    id.irn = rows.data();
    id.jcn = cols.data();
    id.a = values.data();
    id.rhs = nullptr;
    id.nrhs = 0;
  }
  void fac_symbolic() { call(kAnalysis, "analysis"); }
  void fac_numeric() { call(kFactorization, "factorization"); }

  void dosolver(double *x, double *b, int nrhs, int trans) {
    std::copy(b, b + (size_t)nrhs * id.n, x);  // MUMPS overwrites the right-hand sides
    transposed = trans != 0;
    id.nrhs = nrhs;
    id.lrhs = id.n;
    id.rhs = x;
    call(kSolve, "solve");
  }

  // kept as MUMPS_seq keeps it, so that FreeFEM decides a new factorization the same way
  void UpdateState() {
    if (A.GetReDoNumerics()) ++numerics;
    if (A.GetReDoSymbolic()) ++symbolics;
    ChangeCodeState(A.n, symbolics, numerics);
  }

 private:
  HashMatrix<int, double> &A;
  long verb;
  DMUMPS_STRUC_C id;
  std::vector<int> rows, cols;
  std::vector<double> values;
  bool transposed = false;
  int numerics = 0, symbolics = 0;

  int &icntl(int i) { return id.icntl[i - 1]; }

  // set before every call: MUMPS's init resets them
  void controls() {
    icntl(1) = icntl(2) = icntl(3) = kStdout;
    icntl(4) = verb == 0 ? 0 : std::min(std::max(verb - 2, 1L), 4L);
    icntl(5) = 0;    // an assembled matrix
    icntl(7) = kAmd;
    icntl(9) = transposed ? 0 : 1;
    icntl(11) = (id.job == kSolve && verb > 99) ? (verb > 999 ? 1 : 2) : 0;  // error analysis only when asked
    icntl(18) = 0;   // the matrix on the host
  }

  void call(int job, const char *what) {
    id.job = job;
    controls();
    dmumps_c(&id);
    if (id.info[0] != 0) {  // MUMPS_seq stops on warnings too: the same here
      cout << " fsi_mumps " << what << ": MUMPS INFO(1) = " << id.info[0] << ", INFO(2) = " << id.info[1] << endl;
      ErrorExec("fsi_mumps", id.info[0]);
    }
  }
};

const int FsiMumps::orTypeSol = 1 | 2 | 4 | 8 | 16 | 32;  // any real matrix, sequential

void Load_Init() {
  addsolver<FsiMumps>("FSIMUMPS", 50, 1);  // 1: also FreeFEM's SPARSESOLVER
  setptrstring(def_solver, "FSIMUMPS");
}

}  // namespace

LOADFUNC(Load_Init)
