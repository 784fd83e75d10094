"""`mavlaunch bench planning` over many seeds: one row per seed.

Runs `BIN bench planning --queries N --seed S --json --no-diagnoses` for
each seed and prints a Markdown table: solved, the median and p95 over the
solved queries (wall and thread CPU), and the median of each query class
(`planning::bench::queries` alternates them: even ids put the tool at a
pose in the launch region, odd ids at the pose of a random free
configuration). Then the distribution over seeds and the worst seed.

    python3 benches/peers/planning/seeds.py --bin target/release/mavlaunch --seeds 1-50
"""

import argparse
import json
import statistics
import subprocess


def pct(sorted_values, p):
    if not sorted_values:
        return float("nan")
    return sorted_values[round((len(sorted_values) - 1) * p)]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True)
    ap.add_argument("--seeds", default="1-50", help="FIRST-LAST")
    ap.add_argument("--queries", type=int, default=100)
    a = ap.parse_args()
    first, last = (int(v) for v in a.seeds.split("-"))
    rows = []
    print("| seed | solved | median ms | p95 ms | median CPU ms | launch-region median ms (solved) | random-pose median ms (solved) |")
    print("|---|---|---|---|---|---|---|")
    for seed in range(first, last + 1):
        out = subprocess.run(
            [a.bin, "bench", "planning", "--queries", str(a.queries), "--seed", str(seed),
             "--json", "--no-diagnoses"],
            check=False, capture_output=True, text=True,
        )
        r = json.loads(out.stdout)
        solved = [q for q in r["per_query"] if q["solved"]]
        launch = sorted(q["total_ms"] for q in solved if q["id"] % 2 == 0)
        random_pose = sorted(q["total_ms"] for q in solved if q["id"] % 2 == 1)
        row = {
            "seed": seed,
            "solved": r["solved"],
            "median": r["median_ms"],
            "p95": r["p95_ms"],
            "median_cpu": r["median_cpu_ms"],
            "launch": pct(launch, 0.5),
            "launch_n": len(launch),
            "random": pct(random_pose, 0.5),
            "random_n": len(random_pose),
        }
        rows.append(row)
        print(f"| {seed} | {row['solved']} | {row['median']:.3f} | {row['p95']:.2f} | {row['median_cpu']:.3f} "
              f"| {row['launch']:.2f} ({row['launch_n']}) | {row['random']:.3f} ({row['random_n']}) |", flush=True)
    medians = sorted(r["median"] for r in rows)
    worst = max(rows, key=lambda r: r["median"])
    print()
    print(f"medians over {len(rows)} seeds: min {medians[0]:.3f} ms, median {statistics.median(medians):.3f} ms, "
          f"max {medians[-1]:.3f} ms (seed {worst['seed']}, its p95 {worst['p95']:.2f} ms); "
          f"seeds with a median <= 0.25 ms: {sum(1 for m in medians if m <= 0.25)}")


if __name__ == "__main__":
    main()
