#!/usr/bin/env bash
# Regenerates every committed file under results/ (run from anywhere; writes into the repo).
set -euo pipefail
cd "$(dirname "$0")/.."
python sweeps/run_all.py                                             # the thirteen sweep studies and their combined report
hyperjax sweep configs/digital.yaml --out results/digital --overwrite   # the digital implementations, the chain
hyperjax sweep configs/digital_servo.yaml --out results/digital_servo --overwrite   # and the servo
hyperjax sweep configs/integral.yaml --out results/integral --overwrite   # integral action, the chain
hyperjax sweep configs/integral_servo.yaml --out results/integral_servo --overwrite   # and the servo
hyperjax sweep configs/output_feedback.yaml --out results/output_feedback --overwrite   # observers, the chain
hyperjax sweep configs/output_feedback_servo.yaml --out results/output_feedback_servo --overwrite   # and the servo
hyperjax sweep configs/upgrade.yaml --out results/upgrade --overwrite   # a user's LQR gain upgraded
hyperjax figures configs/paper.yaml --out results/paper --overwrite   # the paper's Figs. 1-8 and REPORT.md
hyperjax tune configs/tune_delay_noise.yaml --out results/tune_delay_noise --overwrite
hyperjax worstcase configs/worstcase.yaml --out results/worstcase --overwrite   # worst cases, margins, exponents
hyperjax bench --out results/bench.csv --overwrite                    # throughput vs baselines
hyperjax bench --scaling --out results/bench.csv --overwrite          # cost against n, horizon, batch, Dask
hyperjax bench --precision-study --out results/bench.csv --overwrite  # float32 against float64
hyperjax bench --programs --out results/bench.csv --overwrite          # programs per study: trace, lower, compile seconds, op counts
