#!/usr/bin/env bash
# Interleaved throughput of the explicit step on the peer scene, an earlier commit against
# the working tree (docs/performance.md: a redesign must keep it within 5 %). A
# measurement, not a test:
#   bash benches/old_vs_new.sh OLD_COMMIT [REPEATS]
# Builds examples/perf_peer at OLD_COMMIT (in a temporary worktree, its own target
# directory) and here, runs old and new alternately REPEATS times (default 5) at 99,856
# disks (400 steps) and 1,000,000 disks (40 steps) with 1 and 2 threads, and prints every
# run, then the medians and the new/old ratio.
set -eu
OLD=${1:?old commit}
REPEATS=${2:-5}
WORK=$(mktemp -d)
git worktree add --detach "$WORK/old" "$OLD" >/dev/null 2>&1
(cd "$WORK/old" && CARGO_TARGET_DIR="$WORK/target-old" cargo build --release --example perf_peer >/dev/null 2>&1)
cargo build --release --example perf_peer >/dev/null 2>&1
cp "$WORK/target-old/release/examples/perf_peer" "$WORK/perf_old"
cp target/release/examples/perf_peer "$WORK/perf_new"
git worktree remove --force "$WORK/old"
printf "code\tN\tsteps\tthreads\trep\tparticle_steps_per_s\tmaxrss_MB\n" | tee "$WORK/runs.tsv"
for N in 99856 1000000; do
  case $N in 99856) S=400;; 1000000) S=40;; esac
  for rep in $(seq 1 "$REPEATS"); do
    for w in 1 2; do
      for code in old new; do
        /usr/bin/time -f "%M" -o "$WORK/t.txt" "$WORK/perf_$code" $N $S $w > "$WORK/o.log" 2>/dev/null
        pst=$(sed -n 's/particle_steps_per_s=//p' "$WORK/o.log")
        rss=$(tail -1 "$WORK/t.txt")
        printf "%s\t%s\t%s\t%s\t%s\t%s\t%.0f\n" $code $N $S $w $rep "$pst" "$(echo "$rss/1024" | bc -l)" | tee -a "$WORK/runs.tsv"
      done
    done
  done
done
python3 - "$WORK/runs.tsv" <<'PY'
import csv, statistics, sys
rows = list(csv.DictReader(open(sys.argv[1]), delimiter="\t"))
print("\nN\tthreads\told_median\tnew_median\tnew/old\told_MB\tnew_MB")
for n in ["99856", "1000000"]:
    for w in ["1", "2"]:
        med = {}
        mem = {}
        for code in ["old", "new"]:
            sel = [r for r in rows if r["code"] == code and r["N"] == n and r["threads"] == w]
            med[code] = statistics.median(float(r["particle_steps_per_s"]) for r in sel)
            mem[code] = statistics.median(float(r["maxrss_MB"]) for r in sel)
        print(f"{n}\t{w}\t{med['old']:.4e}\t{med['new']:.4e}\t{med['new']/med['old']:.3f}\t{mem['old']:.0f}\t{mem['new']:.0f}")
PY
rm -rf "$WORK"
