"""Mutated specs and designs (issue 16): every one must load, or be refused with a SwregError (exit 2).

    python benchmarks/fuzz_inputs.py [SEED]

Each run mutates the built-in spec and its synthesized design 700 times each (1 to 3 values replaced
by huge, non-finite, wrong-type or empty ones, fields removed or added), loads them with
``spec_from_dict`` / ``design_from_dict``, synthesizes every 10th loaded spec, verifies every 7th
loaded design (depth 4, 1 s), and counts the errors that are not a ``SwregError``: the internal
errors (exit 3) of the command line.
"""

import copy
import random
import sys
import time
import warnings
from collections import Counter

from plant_fmu import SwregError, default_spec, spec_from_dict
from regulator_fmu import design_from_dict, synthesize, verify

warnings.simplefilter("ignore")
random.seed(int(sys.argv[1]) if len(sys.argv) > 1 else 0)
spec = default_spec()
S = spec.to_dict()
D = synthesize(spec).to_dict()
VALUES = [10**400, -10**400, 1e300, -1e300, 1e307, float("nan"), float("inf"), 0, -1, 0.0, True, None, "x", "0.5",
          [], {}, [[]], [[1, 2], [3]], 2**63, 1e-320, -0.0, [1e300] * 3]

def paths(o, p=()):
    yield p
    if isinstance(o, dict):
        for k, v in o.items():
            yield from paths(v, p + (k,))
    elif isinstance(o, list) and len(o) < 50:
        for i, v in enumerate(o):
            yield from paths(v, p + (i,))

def mutate(o):
    o = copy.deepcopy(o)
    ps = [p for p in paths(o) if p]
    for _ in range(random.randint(1, 3)):
        p = random.choice(ps)
        parent = o
        try:
            for k in p[:-1]:
                parent = parent[k]
            r = random.random()
            if r < 0.15 and isinstance(parent, dict):
                parent.pop(p[-1], None)
            elif r < 0.25 and isinstance(parent, dict):
                parent["extra_field"] = 1
            else:
                parent[p[-1]] = copy.deepcopy(random.choice(VALUES))
        except (KeyError, IndexError, TypeError):
            pass
    return o

counts = {"spec ok": 0, "spec refused": 0, "synthesized": 0, "design ok": 0, "design refused": 0, "verified": 0}
bad = []
t0 = time.time()
for k in range(700):
    m = mutate(S)
    try:
        loaded = spec_from_dict(m)
        counts["spec ok"] += 1
    except SwregError:
        counts["spec refused"] += 1
        continue
    except Exception as e:
        bad.append(("spec", type(e).__name__, str(e)[:100]))
        continue
    if counts["spec ok"] % 10 == 0:
        try:
            synthesize(loaded)
            counts["synthesized"] += 1
        except SwregError:
            counts["spec refused"] += 1
        except Exception as e:
            bad.append(("synthesize", type(e).__name__, str(e)[:100]))
for k in range(700):
    m = mutate(D)
    try:
        d = design_from_dict(m)
        counts["design ok"] += 1
    except SwregError:
        counts["design refused"] += 1
        continue
    except Exception as e:
        bad.append(("design", type(e).__name__, str(e)[:100]))
        continue
    if k % 7 == 0:
        try:
            verify(d.spec or spec, d, depth=4, max_seconds=1, use_lmi=False)
            counts["verified"] += 1
        except SwregError:
            counts["design refused"] += 1
        except Exception as e:
            bad.append(("verify", type(e).__name__, str(e)[:100]))
print(counts, "internal errors:", len(bad), f"{time.time() - t0:.0f} s")
for row, n in Counter(bad).most_common(10):
    print(n, row)
