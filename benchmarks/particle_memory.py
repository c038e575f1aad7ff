"""Peak memory of a particle batch against rimppl.evaluation.memory's estimate.

Each case runs in its own process (the peak resident set is a per-process high-water mark):
the ``tiny`` preset's shape on 4x4 Sudoku, 16 problems x K particles, verifier weights, the
preset's supervision steps. Prints the measured peak per particle as a multiple of one state
((P + L) x D floats) beside the estimate's factor; the estimate must stay above.

    python benchmarks/particle_memory.py                  # about a minute, up to ~1.5 GB
"""

from __future__ import annotations

import json
import subprocess
import sys

CASE = """
import json, resource, sys, torch
from dataclasses import replace
torch.set_num_threads(1)
from rimppl.evaluation.memory import particle_bytes
from rimppl.evaluation.particles import ParticleConfig, run_particles
from rimppl.training.presets import PRESETS
from rimppl.training.trained import build_reasoner
program, K, dim = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
cfg = replace(PRESETS.build("tiny"), program=program, dim=dim,
              task_options={"grid": "4x4", "num_blanks": 4, "test_size": 16})
task = cfg.build_task()
r = build_reasoner(cfg, task.meta).eval()
m0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
run_particles(r, task, task.test_split(), ParticleConfig(particles=K), sup_steps=cfg.max_sup_steps,
              batch_size=16)
peak = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - m0) * 1024 / (16 * K)
state = (r.config.puzzle_emb_len + r.config.seq_len) * r.config.dim * 4
print(json.dumps({"measured": peak / state, "estimate": particle_bytes(r) / state}))
"""


def main() -> None:
    cases = [("trm", 250, 16), ("trm", 1000, 16), ("trm", 250, 64), ("hrm", 250, 16),
             ("rimformer", 250, 16)]  # fmt: skip
    print(f"{'program':>10} {'K':>5} {'D':>4} {'measured':>9} {'estimate':>9}  (x one state)")
    for program, k, dim in cases:
        out = subprocess.run([sys.executable, "-c", CASE, program, str(k), str(dim)],
                             capture_output=True, text=True, check=True)  # fmt: skip
        row = json.loads(out.stdout.strip().splitlines()[-1])
        print(f"{program:>10} {k:>5} {dim:>4} {row['measured']:9.1f} {row['estimate']:9.1f}")


if __name__ == "__main__":
    main()
