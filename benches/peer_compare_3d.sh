#!/usr/bin/env bash
# Interleaved throughput comparison of viscodem's explicit step in 3D against LAMMPS
# gran/hooke on the FCC peer scene (108,000 spheres; see docs/performance.md). A
# measurement, not a test:
#   apt-get install -y lammps time; bash benches/peer_compare_3d.sh PEER_DIR [REPEATS]
# PEER_DIR holds in.lammps3d and gen_fcc.py (the peer decks). Per repeat: viscodem 1 thread,
# LAMMPS 1 rank, viscodem 2 threads, LAMMPS 2 ranks. Prints one TSV line per run.
set -eu
PEER=$(cd "${1:?peer directory with in.lammps3d and gen_fcc.py}" && pwd)
REPEATS=${2:-5}
WORK=$(mktemp -d)
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_btl_vader_single_copy_mechanism=none
cargo build --release --example perf_peer >/dev/null 2>&1
OURS=target/release/examples/perf_peer
N=108000
S=200
python3 "$PEER/gen_fcc.py" 30 30 30 "$WORK/fcc.data"
printf "code\tN\tsteps\tworkers\trep\tparticle_steps_per_s\tmaxrss_MB\n"
for rep in $(seq 1 "$REPEATS"); do
  for w in 1 2; do
    /usr/bin/time -f "%M" -o "$WORK/t.txt" $OURS 3d $N $S $w > "$WORK/o.log" 2>/dev/null
    rate=$(sed -n 's/^particle_steps_per_s=//p' "$WORK/o.log")
    printf "viscodem\t%s\t%s\t%s\t%s\t%s\t%.0f\n" $N $S $w $rep "$rate" "$(echo "$(tail -1 "$WORK/t.txt")/1024" | bc -l)"
    if [ $w -gt 1 ]; then pre="mpirun -np $w"; else pre=""; fi
    (cd "$WORK" && /usr/bin/time -f "%M" -o t.txt $pre lmp -in "$PEER/in.lammps3d" -var data fcc.data \
      -var nsteps $S -var F 5e-7 -var model hooke -log none -echo none > l.log 2>&1)
    loop=$(awk '/^Loop time of/{print $4}' "$WORK/l.log")
    printf "lammps-hooke\t%s\t%s\t%s\t%s\t%.4e\t%.0f\n" $N $S $w $rep "$(echo "$N*$S/$loop" | bc -l)" "$(echo "$(tail -1 "$WORK/t.txt")/1024" | bc -l)"
  done
done
rm -rf "$WORK"
