#!/bin/bash
# Install size and time of edgedeform's plain install and of each extra, each into a fresh
# virtual environment (pip's cache as it is; the times depend on the network and the machine).
#   pip wheel --no-deps -w dist . && tools/install_sizes.sh dist/edgedeform-*.whl /tmp/sizes
set -u
wheel=$(realpath "$1")
scratch=${2:-$(mktemp -d)}
mkdir -p "$scratch"
for extra in "" "[gui]" "[batch]" "[all]"; do
  env="$scratch/venv$(echo "$extra" | tr -d '[]')"
  rm -rf "$env"
  python3 -m venv "$env"
  "$env/bin/python" -m pip install -q --upgrade pip >/dev/null 2>&1
  start=$(date +%s.%N)
  "$env/bin/python" -m pip install -q "edgedeform$extra @ file://$wheel" >"$env.log" 2>&1
  status=$?
  end=$(date +%s.%N)
  packages=$("$env/bin/python" -m pip list 2>/dev/null | tail -n +3 | wc -l)
  echo "${extra:-plain}: status $status, $(echo "$end - $start" | bc) s, $packages packages," \
       "$(du -sm "$env" | cut -f1) MB"
done
