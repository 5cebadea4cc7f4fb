#!/usr/bin/env bash
# Device jobs (session 5): bash devjobs.sh icp|batch   (results under $OUT)
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
ln -sfn ../kernels growsplat/kernels
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
echo "cpus: $(nproc) $(lscpu | grep 'Model name' | sed 's/  */ /g')"
start=$(date +%s)
left() { echo $(( $1 - ($(date +%s) - start) )); }
o3d() {
  if [ ! -d /tmp/o3d/site/open3d ]; then
    mkdir -p /tmp/o3d && cat /tmp/o3d.part00 .device/b2/o3d.part01 | xz -d -T4 | tar x -C /tmp/o3d
  fi
  export PYTHONPATH=$PYTHONPATH:/tmp/o3d/site
  if ! python3 -c "import open3d" 2>/dev/null; then export LD_LIBRARY_PATH=/tmp/o3d/libs; fi
  python3 -c "import open3d, os; print('open3d', open3d.__version__, 'LD', os.environ.get('LD_LIBRARY_PATH'))" 2>&1 | tail -2
}
batch() {
  timeout $(left $1) python3 tools/bench_batch.py --profile throughput --device cuda --variants $2 --work /tmp/bb --out $OUT/batch >> $OUT/log.txt 2>&1
  echo "batch $2 rc=$? at $(( $(date +%s) - start )) s" >> $OUT/log.txt
  cp /tmp/bb/results-*.json $OUT/ 2>/dev/null
}
case "$1" in
icp)
  o3d >> $OUT/log.txt 2>&1
  GROWSPLAT_CPU_RESULTS=$PWD/.device/b2/parity.npz timeout $(left 120) python3 -m pytest -m cuda -q -s -p no:cacheprovider tests/test_icp.py > $OUT/cuda_tests.txt 2>&1
  tail -n 4 $OUT/cuda_tests.txt
  timeout $(left 300) python3 tools/bench_icp.py --device cuda --baselines open3d kiss --sizes 50000 200000 --out $OUT/icp.json >> $OUT/log.txt 2>&1
  timeout $(left 420) python3 tools/bench_icp.py --device cuda --baselines open3d kiss --sizes 1000000 --repeat 1 --out $OUT/icp_1m.json >> $OUT/log.txt 2>&1
  batch 585 loop;;
batch)
  batch 585 "$2";;
esac
echo "job $1 done in $(( $(date +%s) - start )) s"; tail -n 30 $OUT/log.txt
