#!/bin/bash
set -e
cd "$(dirname "$0")/.."
mkdir -p runs/arms
rm -rf runs/arms/demos runs/arms/eval
.venv/bin/vfil collect --robot dynamixel --emulate --out runs/arms/demos --frequencies 0.4,0.6,0.8 --heights-cm 15 --repeats 1 --seconds 10 --lead-in 1
.venv/bin/vfil inspect runs/arms/demos
.venv/bin/vfil evaluate --robot dynamixel --emulate --data runs/arms/demos --methods playback --labels 0.2,0.6,1.0,1.4 --heights-cm 15 --trials 1 --seconds 12 --out runs/arms/eval
