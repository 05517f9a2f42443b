#!/usr/bin/env bash
# One full call on the GPU machine (device tool), after the wheel parts were copied to /root/dev
# (see ../shared/tools/device-pack): installs them, then runs side by side, on its 16 cores,
#   bench:   cold compile + timing on cuda:0 of rnea+constraints, slice+jacobian, planning_iteration, the batch
#            stage (nworld 1, 100), planning_batch (100 worlds, SOLVER_PROCS IPOPT processes) and candidates (M 256, 4096), with
#            each kernel's GPU time (--kernel-times) -> $OUT/bench.txt; on one CPU core beside it
#            rnea+constraints and batch -> $OUT/bench_cpu.txt
#   gpuloop: the batched closed loop vs bare MuJoCo-Warp, nworld 1,16,300, graph unroll (LOOP_GRAPHS; 'while' cannot hold
#            mujoco_warp 4.0.0's step) -> $OUT/gpuloop.txt
#   gpustudy: `waitr study --random 16 --max-iterations 20 --methods waitr+graph --device cuda --sim mujoco_warp
#            --solver-procs 14` (issue 11's table row)                        -> $OUT/gstudy.txt
#   armtd:   ARMTD's batched planning iteration, nworld ARMTD_NWORLD (default 1,100), batch vs one world
#            after another (benchmarks/bench_armtd_batch.py)                  -> $OUT/armtd_batch.txt
#   tests:   every CUDA test (-k "cuda or gpu_loop")                          -> $OUT/cuda_tests.txt
# (the GPU parts run one after another, in that order)
#   armtdcpu: Random Obstacles runs of benchmarks/bench_armtd.py on the host's cores: each run of ARMTD_RUNS
#            ("label:args;label:args", default our scenes with the defaults, and the authors' scene style with radius 0.073 under our rules
#            and under --authors) over scenes 0..99 in shards of ARMTD_SHARD scenes, ARMTD_PROCS at once
#                                                                             -> $OUT/armtd_<label>_<shard>.{log,json}
#   armtd_authors: ARMTD on the authors' 100 saved scenes (scenarios/armtd_authors), set-ups paper and authors,
#            AUTHORS_PROCS (default 16) trials at once until AUTHORS_S seconds (default LIMIT_S); resumes from
#            runs/armtd_authors (carry an earlier call's $OUT/armtd_authors back in there)
#                                                                             -> $OUT/armtd_authors/{results.jsonl,summary.json,table.md}, $OUT/armtd_authors.log
#   armtd_final: ARMTD on the authors' 100 saved scenes once, in the set-ups chosen on held-out scenes (issue 24;
#            docs/armtd.md armtd11): FINAL_SETUPS (default paper_rrt,authors_rrt: bench_armtd_authors.SETUP_SPECS),
#            FINAL_PROCS (default 16) trials at once until FINAL_S seconds (default LIMIT_S), FINAL_SCENES (default all 100;
#            e.g. 0,57 for a CPU check); resumes from runs/armtd_final
#                                                                             -> $OUT/armtd_final/{results.jsonl,summary.json,table.md}, $OUT/armtd_final.log
#   armtd_mst: MST on one quiet core in the same run as the baseline set-up (issue 24 item 6):
#            bench_armtd_authors.py --serial --core MST_CORE (default 2), set-ups paper and authors interleaved scene by
#            scene in one process, on MST_SCENES (default one scene per box count: 0,10,...,90), until MST_S seconds
#            (default LIMIT_S); resumes from runs/armtd_mst. Run it alone (PARTS=armtd_mst) so that the core is quiet
#                                                                             -> $OUT/armtd_mst/{results.jsonl,summary.json,table.md}, $OUT/armtd_mst.log
#   study:   `waitr study --random 100 --seed 0` at the default protocol, 12 workers, until STUDY_S seconds,
#      resuming runs/study100 (carry an earlier call's $OUT/study100.tgz back in as runs/carry.tgz)
#   study25: issue 25's targets side by side, one after the other on the whole host: the full protocol
#            `waitr study --random S25_N (100) --seed 0` with the service driver, planning service on cuda
#            (--workers S25_WORKERS (12) actors on MuJoCo C, --solver S25_GPU_SOLVER (ipopt; device: the batched device
#            solver), --solver-procs S25_SOLVER (3)), cut at S25_GPU_S (255 s),
#            then CPU-only (--device cpu --workers S25_CPU_WORKERS (16), --driver S25_CPU_DRIVER (auto)) cut at
#            S25_CPU_S (255 s); trials done, wall, outcomes per method and the plan compute / latency medians
#                                                                             -> $OUT/study25.txt (+ _gpu/_cpu logs)
#            (it runs alone: PARTS=study25; S25_DEVICE=cpu runs its CPU form here, e.g. S25_N=2 with S25_ARGS)
#   devsolver: the batched device NLP solver (issue 23 item 1), alone (PARTS=devsolver): on DS_DEVICE (cuda:0)
#            planning_batch --solver device at nworld DS_NWORLD (1,100,1000; each row records certified,
#            certified_ipopt and max_cost_gap against IPOPT on the same batch, its ref column IPOPT's time with
#            DS_PROCS (14) worker processes), then `waitr study --random DS_N (100) --seed 0 --methods waitr+graph
#            --solver device` on the service driver (DS_WORKERS 12 actors) cut at DS_STUDY_S (240) s (DS_METHODS: other
#            methods); with DS_CPU_S > 0 then the same study CPU-only (IPOPT, process driver, DS_CPU_WORKERS 16) cut there
#                                                                             -> $OUT/devsolver_bench.{txt,json},
#                                                                                $OUT/devsolver_study.txt, $OUT/devsolver_summary.json
#            (its CPU form here: DS_DEVICE=cpu DS_NWORLD=1,2 DS_N=1 DS_STUDY_S=60 DS_WORKERS=1 PARTS=devsolver)
#   devlanes: the device solver's QP kernel at block sizes DL_BLOCKS (1,32,64,128: threads per world, tile
#            reductions) on DL_DEVICE (cuda:0), nworld DL_NWORLD (100,1000), against block size 1, then the CUDA
#            test (tests/test_device_solver.py -m cuda: block sizes 1 and 64 against the CPU)
#                                                                             -> $OUT/devlanes.{txt,json}
#            (its CPU form here: DL_DEVICE=cpu DL_NWORLD=2 DL_BLOCKS=1,64 PARTS=devlanes)
# Run from the repository root there:  STUDY_S=480 bash benchmarks/device_run.sh
# PARTS picks what runs (default "tests bench study"; add gpuloop), e.g. PARTS=study for the study alone.
set -uo pipefail
export PYTHONUNBUFFERED=1 NCCL_NVLS_ENABLE=0
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
if [ ! -d /root/site/warp ] && [ -d /root/dev ]; then   # (no /root/dev: a local run on the installed venv)
  cat /root/dev/part* | tar -x -C /root/dev && python3 -m pip install -q --no-index --no-deps --no-compile \
    --target /root/site /root/dev/wheels/*.whl || exit 1
fi
ln -sfn ../kernels waitr_warp/kernels   # the source tree imports like the installed package
PY="import site, sys; site.addsitedir('/root/site'); sys.path.insert(0, '.')"
command -v nvidia-smi > /dev/null && nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > "$OUT/gpu.txt"
[ -f runs/carry.tgz ] && tar -xzf runs/carry.tgz   # an earlier call's $OUT/study100.tgz
LIM=${LIMIT_S:-540}
PARTS=${PARTS:-tests bench study}
has() { case " $PARTS " in *" $1 "*) return 0;; esac; return 1; }
# GPU work runs one step after another (timings clean); the CPU bench and the study run beside it.
gpu_seq() {
  if has bench; then timeout "${BENCH_S:-420}" python3 -c "$PY
from waitr_warp.bench import main
sys.exit(main(['--device', 'cuda:0', '--cold', '--stages', '${GPU_STAGES:-rnea+constraints,slice+jacobian,planning_iteration,batch,planning_batch,candidates}', '--candidates', '${CANDIDATES:-256,4096}',
               '--intervals', '40', '--nmono', '8', '--nworld', '${NWORLD:-1,100}', '--repeats', '${REPEATS:-10}',
               '--no-tightness', '--no-reference', '--kernel-times', '--arena-layout', '${LAYOUTS:-thread,interleaved}', '--block-dim', '${BLOCKS:-0,256}', '--solver-procs', '${SOLVER_PROCS:-14}']))" > "$OUT/bench.txt" 2>&1; fi
  if has gpustudy; then timeout "${GSTUDY_S:-240}" python3 -c "$PY
from waitr_warp.cli import main
sys.argv = ['waitr', 'study', '--random', '${GSTUDY_N:-16}', '--seed', '0', '--max-iterations', '20', '--methods',
            'waitr+graph', '--device', 'cuda', '--sim', 'mujoco_warp', '--solver-procs', '${SOLVER_PROCS:-14}',
            '--out', '/tmp/gstudy']
main()" > "$OUT/gstudy.txt" 2>&1; fi
  if has gpuloop; then for g in ${LOOP_GRAPHS:-unroll}; do timeout "${LOOP_S:-300}" python3 -c "$PY
from waitr_warp.bench.gpu_loop import main
sys.exit(main(['--device', 'cuda:0', '--nworld', '${LOOP_NWORLD:-1,16,300}', '--graph', '$g']))"
    done > "$OUT/gpuloop.txt" 2>&1; fi
  if has armtd; then timeout "${ARMTD_S:-240}" python3 -c "$PY
sys.argv = ['bench_armtd_batch', '--device', 'cuda:0', '--nworld', '${ARMTD_NWORLD:-1,100}', '--repeats', '5']
import runpy; runpy.run_path('benchmarks/bench_armtd_batch.py', run_name='__main__')" > "$OUT/armtd_batch.txt" 2>&1; fi
  # (the CLI tests start subprocesses: a sitecustomize on PYTHONPATH adds the wheels' folder as a site
  # dir, so their .pth files (pinocchio's) are read too)
  mkdir -p /tmp/sitecust && echo "import site; site.addsitedir('/root/site')" > /tmp/sitecust/sitecustomize.py
  if has tests; then PYTHONPATH="/tmp/sitecust:$PWD${PYTHONPATH:+:$PYTHONPATH}" timeout "${TESTS_S:-$LIM}" python3 -c "$PY
import pytest
sys.exit(pytest.main(['-v', '--tb=short', '-rfs', '-p', 'no:cacheprovider', 'tests', '-k', 'cuda or gpu_loop']))" \
    > "$OUT/cuda_tests.txt" 2>&1; fi
}
gpu_seq &
has armtdcpu && (
  export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
  RUN() { timeout "${ARMTDCPU_S:-$LIM}" python3 -c "$PY
import runpy; sys.argv = ['bench_armtd'] + sys.argv[1:]; runpy.run_path('benchmarks/bench_armtd.py', run_name='__main__')" "$@"; }
  export -f RUN; export PY LIM ARMTDCPU_S
  RUN --scenes 0 --max-iterations 1 > "$OUT/armtd_warm.log" 2>&1   # fills the kernel cache once
  SH=${ARMTD_SHARD:-5}
  IFS=";" read -ra runs <<< "${ARMTD_RUNS:-paper:--scene-style paper;auth_r073:--scene-style authors --link-radius 0.073;auth_full:--scene-style authors --authors}"
  for r in "${runs[@]}"; do lab=${r%%:*}; args=${r#*:}
    for ((j = 0; j < 100; j += SH)); do
      echo "$lab $j $(seq -s, $j $((j + SH - 1))) $args"
    done
  done | xargs -P "${ARMTD_PROCS:-15}" -L 1 bash -c 'lab=$0; j=$1; sc=$2; shift 2
    RUN --scenes "$sc" --json "'"$OUT"'/armtd_${lab}_$j.json" "$@" > "'"$OUT"'/armtd_${lab}_$j.log" 2>&1'
) &
has armtd_authors && (
  export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
  mkdir -p runs/armtd_authors
  # run as a file (its spawned workers import it again), the wheels via EXTRA_SITE
  EXTRA_SITE=/root/site timeout --signal=INT "${AUTHORS_S:-$LIM}" python3 benchmarks/bench_armtd_authors.py \
    --procs "${AUTHORS_PROCS:-16}" --out runs/armtd_authors > "$OUT/armtd_authors.log" 2>&1
  EXTRA_SITE=/root/site python3 benchmarks/bench_armtd_authors.py --tally runs/armtd_authors >> "$OUT/armtd_authors.log" 2>&1
  cp -r runs/armtd_authors "$OUT/"
) &
has armtd_final && (
  export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
  mkdir -p runs/armtd_final
  EXTRA_SITE=/root/site timeout --signal=INT "${FINAL_S:-$LIM}" python3 benchmarks/bench_armtd_authors.py \
    --setups "${FINAL_SETUPS:-paper_rrt,authors_rrt}" --procs "${FINAL_PROCS:-16}" ${FINAL_SCENES:+--scenes "$FINAL_SCENES"} \
    --out runs/armtd_final > "$OUT/armtd_final.log" 2>&1
  EXTRA_SITE=/root/site python3 benchmarks/bench_armtd_authors.py --tally runs/armtd_final >> "$OUT/armtd_final.log" 2>&1
  cp -r runs/armtd_final "$OUT/"
) &
has armtd_mst && (
  export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
  mkdir -p runs/armtd_mst
  EXTRA_SITE=/root/site timeout --signal=INT "${MST_S:-$LIM}" python3 benchmarks/bench_armtd_authors.py --serial \
    --core "${MST_CORE:-2}" --scenes "${MST_SCENES:-0,10,20,30,40,50,60,70,80,90}" --out runs/armtd_mst > "$OUT/armtd_mst.log" 2>&1
  EXTRA_SITE=/root/site python3 benchmarks/bench_armtd_authors.py --tally runs/armtd_mst >> "$OUT/armtd_mst.log" 2>&1
  cp -r runs/armtd_mst "$OUT/"
) &
has bench && ( timeout "$LIM" python3 -c "$PY
from waitr_warp.bench import main
sys.exit(main(['--device', 'cpu', '--cold', '--stages', '${BENCH_STAGES:-rnea+constraints,batch}',
               '--intervals', '40', '--nmono', '8', '--nworld', '${NWORLD:-1,100}', '--repeats', '${REPEATS:-10}',
               '--no-tightness', '--no-reference']))" > "$OUT/bench_cpu.txt" 2>&1 ) &
has study && ( timeout --signal=TERM "${STUDY_S:-480}" python3 -c "$PY
from waitr_warp.cli import main
sys.argv = ['waitr', 'study', '--random', '100', '--seed', '0', '--workers', '${WORKERS:-12}', '--sim', 'mujoco',
            '--out', 'runs/study100']
main()" > "$OUT/study.txt" 2>&1; tar -czf "$OUT/study100.tgz" runs/study100 ) &
wait
has study && ls runs/study100/trials | wc -l >> "$OUT/study.txt"
if has study25; then
  s25() {  # label device workers driver extra-args limit
    rm -rf "/tmp/s25_$1"; local t0=$SECONDS
    timeout --signal=INT --kill-after=10 "$6" python3 -c "$PY
from waitr_warp.cli import main
sys.argv = ['waitr', 'study', '--random', '${S25_N:-100}', '--seed', '0', '--device', '$2', '--workers', '$3',
            '--driver', '$4', '--out', '/tmp/s25_$1'] + '$5 ${S25_ARGS:-}'.split()
main()" > "$OUT/study25_$1.txt" 2>&1
    echo "$1 rc $? wall $((SECONDS - t0)) s" >> "$OUT/study25_walls.txt"
  }
  : > "$OUT/study25_walls.txt"
  s25 gpu "${S25_DEVICE:-cuda}" "${S25_WORKERS:-12}" service "--solver-procs ${S25_SOLVER:-3} --solver ${S25_GPU_SOLVER:-ipopt}" "${S25_GPU_S:-255}"
  s25 cpu cpu "${S25_CPU_WORKERS:-16}" "${S25_CPU_DRIVER:-auto}" "" "${S25_CPU_S:-255}"
  python3 benchmarks/study25_table.py "$OUT/study25_walls.txt" $((3 * ${S25_N:-100})) gpu=/tmp/s25_gpu cpu=/tmp/s25_cpu > "$OUT/study25.txt" 2>&1
  grep -h "driver:\|study done\|shut\|Traceback\|Error" "$OUT"/study25_gpu.txt "$OUT"/study25_cpu.txt >> "$OUT/study25.txt"
  cat "$OUT/study25.txt"
fi
if has devlanes; then
  timeout "${DL_S:-420}" python3 -c "$PY
import runpy
sys.argv = ['devsolver_lanes.py', '--device', '${DL_DEVICE:-cuda:0}', '--nworld', '${DL_NWORLD:-100,1000}', '--blocks', '${DL_BLOCKS:-1,32,64,128}',
            '--json', '$OUT/devlanes.json']
runpy.run_path('benchmarks/devsolver_lanes.py', run_name='__main__')" > "$OUT/devlanes.txt" 2>&1
  echo "lanes rc $?" >> "$OUT/devlanes.txt"
  if [ "${DL_DEVICE:-cuda:0}" != cpu ]; then
    mkdir -p /tmp/sitecust && echo "import site; site.addsitedir('/root/site')" > /tmp/sitecust/sitecustomize.py
    PYTHONPATH="/tmp/sitecust:$PWD${PYTHONPATH:+:$PYTHONPATH}" timeout 300 python3 -c "$PY
import pytest
sys.exit(pytest.main(['-q', '--tb=short', '-rfs', '-p', 'no:cacheprovider', 'tests/test_device_solver.py', '-m', 'cuda']))" >> "$OUT/devlanes.txt" 2>&1
    echo "cuda test rc $?" >> "$OUT/devlanes.txt"
  fi
  grep -v "^Module\\|^Warp\\|^   " "$OUT/devlanes.txt" | tail -20
fi
if has devsolver; then
  timeout "${DS_BENCH_S:-420}" python3 -c "$PY
from waitr_warp.bench import main
sys.exit(main(['--device', '${DS_DEVICE:-cuda:0}', '--stages', 'planning_batch', '--solver', 'device', '--nworld', '${DS_NWORLD:-1,100,1000}',
               '--intervals', '40', '--nmono', '8', '--repeats', '${DS_REPEATS:-5}', '--no-tightness', '--solver-procs', '${DS_PROCS:-14}',
               '--json', '$OUT/devsolver_bench.json']))" > "$OUT/devsolver_bench.txt" 2>&1
  echo "bench rc $?" >> "$OUT/devsolver_bench.txt"
  rm -rf /tmp/ds_study; t0=$SECONDS
  ds_dev=${DS_DEVICE:-cuda:0}; ds_driver=service; [ "$ds_dev" = cpu ] && ds_driver=process
  timeout --signal=INT --kill-after=10 "${DS_STUDY_S:-240}" python3 -c "$PY
from waitr_warp.cli import main
sys.argv = ['waitr', 'study', '--random', '${DS_N:-100}', '--seed', '0', '--methods', '${DS_METHODS:-waitr+graph}', '--solver', 'device',
            '--device', '${ds_dev%%:*}', '--workers', '${DS_WORKERS:-12}', '--driver', '$ds_driver', '--out', '/tmp/ds_study']
main()" > "$OUT/devsolver_study.txt" 2>&1
  echo "study rc $? wall $((SECONDS - t0)) s" >> "$OUT/devsolver_study.txt"
  [ -f /tmp/ds_study/summary.json ] && cp /tmp/ds_study/summary.json "$OUT/devsolver_summary.json"
  ls /tmp/ds_study/trials 2>/dev/null | wc -l | sed 's/^/trial records: /' >> "$OUT/devsolver_study.txt"
  if [ "${DS_CPU_S:-0}" -gt 0 ]; then   # the same study CPU-only (issue 25's baseline), IPOPT, the process driver
    rm -rf /tmp/ds_cpu; t0=$SECONDS
    timeout --signal=INT --kill-after=10 "$DS_CPU_S" python3 -c "$PY
from waitr_warp.cli import main
sys.argv = ['waitr', 'study', '--random', '${DS_N:-100}', '--seed', '0', '--methods', '${DS_METHODS:-waitr+graph}', '--solver', 'ipopt',
            '--device', 'cpu', '--workers', '${DS_CPU_WORKERS:-16}', '--driver', 'process', '--out', '/tmp/ds_cpu']
main()" > "$OUT/devsolver_cpu.txt" 2>&1
    echo "cpu study rc $? wall $((SECONDS - t0)) s" >> "$OUT/devsolver_cpu.txt"
    [ -f /tmp/ds_cpu/summary.json ] && cp /tmp/ds_cpu/summary.json "$OUT/devsolver_cpu_summary.json"
    ls /tmp/ds_cpu/trials 2>/dev/null | wc -l | sed 's/^/trial records: /' >> "$OUT/devsolver_cpu.txt"
    python3 -c "$PY
import json, pathlib, collections
for tag, d in (('device solver, service, cuda', '/tmp/ds_study'), ('CPU only, IPOPT, process', '/tmp/ds_cpu')):
    c = collections.Counter()
    for f in pathlib.Path(d, 'trials').glob('*.json'):
        r = json.loads(f.read_text()); c[(r.get('method'), r.get('outcome'))] += 1
    print(tag, dict(sorted(c.items())))" >> "$OUT/devsolver_cpu.txt" 2>&1
    tail -4 "$OUT/devsolver_cpu.txt"
  fi
  tail -5 "$OUT/devsolver_bench.txt"; tail -25 "$OUT/devsolver_study.txt"
fi
