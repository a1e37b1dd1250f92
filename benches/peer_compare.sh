#!/usr/bin/env bash
# Interleaved (A B A B) throughput comparison of viscodem's explicit step against LAMMPS
# gran/hooke on the peer scene (see docs/performance.md). A measurement, not a test:
#   apt-get install -y lammps liggghts time bc; bash benches/peer_compare.sh PEER_DIR [REPEATS]
# PEER_DIR holds in.lammps, in.liggghts and gen_lattice.py (the peer decks). LIGGGHTS runs
# when it is installed. Prints one TSV line per run.
set -eu
PEER=$(cd "${1:?peer directory with in.lammps and gen_lattice.py}" && pwd)
REPEATS=${2:-3}
WORK=$(mktemp -d)
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_btl_vader_single_copy_mechanism=none
cargo build --release --example perf_peer >/dev/null 2>&1
OURS=target/release/examples/perf_peer
printf "code\tN\tsteps\tworkers\trep\tparticle_steps_per_s\tmaxrss_MB\n"
for N in 99856 1000000; do
  case $N in 99856) dims="316 316"; S=400;; 1000000) dims="1000 1000"; S=40;; esac
  python3 "$PEER/gen_lattice.py" $dims "$WORK/hex_$N.data"
  for rep in $(seq 1 "$REPEATS"); do
    for w in 1 2; do
      if [ $w -gt 1 ]; then pre="mpirun -np $w"; else pre=""; fi
      (cd "$WORK" && /usr/bin/time -f "%M" -o t.txt $pre lmp -in "$PEER/in.lammps" -var data "hex_$N.data" \
        -var nsteps $S -var F 5e-7 -var model hooke -log none -echo none > l.log 2>&1)
      loop=$(awk '/^Loop time of/{print $4}' "$WORK/l.log")
      rss=$(tail -1 "$WORK/t.txt")
      printf "lammps-hooke\t%s\t%s\t%s\t%s\t%.4e\t%.0f\n" $N $S $w $rep "$(echo "$N*$S/$loop" | bc -l)" "$(echo "$rss/1024" | bc -l)"
      if command -v liggghts >/dev/null 2>&1; then
        (cd "$WORK" && /usr/bin/time -f "%M" -o t.txt $pre liggghts -in "$PEER/in.liggghts" -var data "hex_$N.data" \
          -var nsteps $S -var F 5e-7 -log none -echo none > g.log 2>&1)
        loop=$(awk '/^Loop time of/{print $4}' "$WORK/g.log")
        rss=$(tail -1 "$WORK/t.txt")
        printf "liggghts\t%s\t%s\t%s\t%s\t%.4e\t%.0f\n" $N $S $w $rep "$(echo "$N*$S/$loop" | bc -l)" "$(echo "$rss/1024" | bc -l)"
      fi
      /usr/bin/time -f "%M" -o "$WORK/o.txt" $OURS $N $S $w > "$WORK/o.log" 2>/dev/null
      pst=$(sed -n 's/particle_steps_per_s=//p' "$WORK/o.log")
      rss=$(tail -1 "$WORK/o.txt")
      printf "viscodem\t%s\t%s\t%s\t%s\t%s\t%.0f\n" $N $S $w $rep "$pst" "$(echo "$rss/1024" | bc -l)"
    done
  done
done
rm -rf "$WORK"
