"""Cost of the certificate proofs (issue 15): the worked example and n = 60 with 8 modes.

For each case: the synthesis (not part of the proof, for scale), the
block-triangular proof of the loop (every block norm by a verified Cholesky
with an exact residual), the rigorous JSR lower bound (search budget and
interval re-evaluation), and, on one matrix ``rate^2 S - H^T S H`` of the
observer block, the two positive-definiteness proofs compared: the verified
Cholesky against an exact LDL^T over the rationals (fraction-free LU,
``fmpz_mat.fflu``).  The LDL^T of the loop's full order is timed on one
``rho^2 P - A^T P A`` with a random well-conditioned ``P`` (skipped with
``--no-ldl``, it takes about 17 s at order 124).

Usage: python benchmarks/bench_proof.py [--no-ldl] [--only example|n60]
"""

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))


def _time(f):
    t = time.perf_counter()
    out = f()
    return out, time.perf_counter() - t


def case(name, spec, ldl):
    import numpy as np

    from regulator_fmu import synthesize
    from regulator_fmu.closed_loop import closed_loop_matrices, exact_loop_matrices
    from regulator_fmu.jsr import jsr_lower
    from regulator_fmu.lyapunov import structured_certificate
    from regulator_fmu.proof import exact, is_positive_definite_exact

    design, t_syn = _time(lambda: synthesize(spec))
    loops, t_exact = _time(lambda: exact_loop_matrices(spec, design))
    proof, t_block = _time(lambda: structured_certificate(spec, design))
    As = [c[0] for c in closed_loop_matrices(spec, design)]
    low, t_jsr = _time(lambda: jsr_lower(As))
    d = As[0].shape[0]
    rng = np.random.default_rng(0)
    X = rng.standard_normal((d, d))
    P = X @ X.T / d + np.eye(d)
    Q = exact(0.99 ** 2 * P - As[0].T @ P @ As[0] * (0.5 / max(np.linalg.norm(As[0], 2) ** 2, 1.0)))
    chol, t_chol = _time(lambda: is_positive_definite_exact(Q, method="cholesky"))
    row = {"case": name, "order": d, "modes": len(As), "synthesis": t_syn, "exact loop": t_exact,
           "block proof": proof.seconds, "block proof incl. setup": t_block, "rate": proof.rate, "ok": proof.ok,
           "jsr lower": t_jsr, "jsr depth": low.depth, "chol one": t_chol, "chol ok": chol}
    if ldl:
        ok, t_ldl = _time(lambda: is_positive_definite_exact(Q, method="ldl"))
        row.update({"ldl one": t_ldl, "ldl ok": ok})
    return row


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-ldl", action="store_true", help="skip the exact LDL^T comparison")
    ap.add_argument("--only", choices=("example", "n60"), help="run one case")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    from helpers.systems import random_solvable_spec
    from plant_fmu import default_spec

    print(f"load average {os.getloadavg()[0]:.2f}")
    rows = []
    if args.only in (None, "example"):
        rows.append(case("worked example (n = 6, 2 modes)", default_spec(), not args.no_ldl))
    if args.only in (None, "n60"):
        rows.append(case("n = 60, 8 modes (m = 3, p = 2)", random_solvable_spec(60, 3, 2, 8), not args.no_ldl))
    print("| case | loop order | synthesis [s] | exact loop [s] | block proof [s] | proven rate | JSR lower "
          "(depth) [s] | verified Cholesky, 1 matrix [s] | exact LDL^T, 1 matrix [s] |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        ldl = f"{r['ldl one']:.3f} ({'PD' if r['ldl ok'] else 'not PD'})" if "ldl one" in r else "skipped"
        print(f"| {r['case']} | {r['order']} | {r['synthesis']:.2f} | {r['exact loop']:.3f} | "
              f"{r['block proof incl. setup']:.3f} | {r['rate']:.6f}{'' if r['ok'] else ' (FAILED)'} | "
              f"{r['jsr lower']:.2f} ({r['jsr depth']}) | {r['chol one']:.3f} ({'PD' if r['chol ok'] else 'not PD'})"
              f" | {ldl} |")
    print(f"load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
