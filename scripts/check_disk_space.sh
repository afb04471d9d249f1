#!/usr/bin/env bash
# Usage: check_disk_space.sh DIR GIB
# Exits 1, saying why, when the file system holding DIR has less than GIB GiB free. The
# project's virtual environment is ~8 GiB installed (torch from PyPI brings its CUDA
# libraries) and pip unpacks its wheels beside it: a disk that fills half way through
# `pip install` leaves a broken venv and an "Errno 28" deep in pip's output.
set -euo pipefail
dir=$1 need_gib=$2
while [ ! -d "$dir" ]; do dir=$(dirname "$dir"); done
free_kib=$(df -Pk "$dir" | awk 'NR == 2 {print $4}')
free_gib=$((free_kib / 1024 / 1024))
if [ "$free_gib" -lt "$need_gib" ]; then
  echo "setup: installing the virtual environment needs about ${need_gib} GiB free on the disk" \
       "holding $dir; ${free_gib} GiB are free. Free some space (old clones, pip's cache:" \
       "'pip cache purge'), or put the venv elsewhere: make VENV=/bigger/disk/venv ..." >&2
  exit 1
fi
