#!/usr/bin/env python3
"""Independent FFT of `evdp simulate --csv` output for the per-piston ripple test
(tests/ripple_cli.rs, issue 12 item 5).

For each CSV: the rows with t_s in [t0, t0 + duration) (the record must hold a whole number of
ripple periods; the caller chooses it), each column's mean removed, numpy's real FFT; reports per
column the frequency of the largest bin above 20 Hz, the single-sided amplitude (2 |X_k| / N) at
that bin and at the bins nearest to --f1 and --f2 (the piston-passing frequency z n and the
odd-z ripple frequency 2 z n), the sample rate and the frequency resolution. JSON on stdout.

usage: ripple_fft.py --t0 S --duration S --f1 HZ --f2 HZ FILE.csv [FILE.csv ...]
"""
import argparse
import json
import sys

try:
    import numpy as np
except ImportError:  # the caller skips (exit code 3 = module missing)
    sys.exit(3)

COLUMNS = ["p_a_pa", "flow_ideal_m3_s", "flow_a_m3_s", "load_moment_nm"]


def analyse(path, t0, duration, f1, f2):
    data = np.genfromtxt(path, delimiter=",", names=True)
    t = data["t_s"]
    sel = (t >= t0 - 1e-9) & (t < t0 + duration - 1e-9)
    n = int(sel.sum())
    if n < 16:
        raise SystemExit(f"{path}: only {n} rows in [{t0}, {t0 + duration}) s")
    ts = t[sel]
    dt = float(np.median(np.diff(ts)))
    fs = 1.0 / dt
    freqs = np.fft.rfftfreq(n, dt)
    out = {"file": path, "rows": n, "fs_hz": fs, "resolution_hz": fs / n, "columns": {}}
    for c in COLUMNS:
        x = data[c][sel]
        mean = float(np.mean(x))
        spec = np.fft.rfft(x - mean)
        amp = 2.0 * np.abs(spec) / n
        band = freqs > 20.0
        k = int(np.argmax(np.where(band, amp, -1.0)))
        k1 = int(np.argmin(np.abs(freqs - f1)))
        k2 = int(np.argmin(np.abs(freqs - f2)))
        out["columns"][c] = {
            "mean": mean,
            "peak_hz": float(freqs[k]),
            "peak_amplitude": float(amp[k]),
            "f1_amplitude": float(amp[k1]),
            "f2_amplitude": float(amp[k2]),
            "rms_ripple": float(np.std(x)),
        }
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--t0", type=float, required=True)
    ap.add_argument("--duration", type=float, required=True)
    ap.add_argument("--f1", type=float, required=True)
    ap.add_argument("--f2", type=float, required=True)
    ap.add_argument("files", nargs="+")
    a = ap.parse_args()
    json.dump([analyse(f, a.t0, a.duration, a.f1, a.f2) for f in a.files], sys.stdout)


if __name__ == "__main__":
    main()
