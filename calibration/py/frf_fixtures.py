#!/usr/bin/env python3
"""Welch / CSD / coherence fixtures for the calibration crate (issue 5).

Writes JSON cases to the folder given as the only argument. Each case holds the input x, the
output y, the sampling rate and the Welch settings, and what scipy.signal computes from them:
csd(x, x) (= welch(x)), welch(y), csd(x, y) and coherence(x, y), all with a Hann window, constant
detrend, one-sided density scaling (the scipy defaults) and the given nperseg/noverlap.
calibration/tests/frf_scipy.rs runs this script and compares its own Welch H1 and coherence.

Cases:
  biquad_noise  white noise through a resonant biquad (a discretised second-order system)
  delay_noise   a 3-sample delay with additive output noise (coherence < 1)
  odd_nperseg   odd segment length, 25 % overlap
"""
import json
import sys

import numpy as np
from scipy import signal


def case(name, x, y, fs, nperseg, noverlap):
    kw = dict(fs=fs, nperseg=nperseg, noverlap=noverlap, window="hann", detrend="constant")
    f, pxx = signal.welch(x, **kw)
    _, pyy = signal.welch(y, **kw)
    _, pxy = signal.csd(x, y, **kw)
    _, coh = signal.coherence(x, y, **kw)
    return {
        "name": name,
        "fs": fs,
        "nperseg": nperseg,
        "noverlap": noverlap,
        "x": x.tolist(),
        "y": y.tolist(),
        "f": f.tolist(),
        "pxx": pxx.tolist(),
        "pyy": pyy.tolist(),
        "pxy_re": pxy.real.tolist(),
        "pxy_im": pxy.imag.tolist(),
        "coherence": coh.tolist(),
        "scipy": __import__("scipy").__version__,
    }


def main():
    out = sys.argv[1]
    rng = np.random.default_rng(20221105)
    fs = 1000.0
    n = 16384
    # resonant biquad: a second-order system f_n = 40 Hz, zeta = 0.2, by the bilinear transform
    wn, zeta = 2 * np.pi * 40.0, 0.2
    b, a = signal.bilinear([wn * wn], [1.0, 2 * zeta * wn, wn * wn], fs)
    x = rng.standard_normal(n)
    y = signal.lfilter(b, a, x)
    c1 = case("biquad_noise", x, y, fs, 1024, 512)
    c1["b"] = b.tolist()
    c1["a"] = a.tolist()
    x2 = rng.standard_normal(n)
    y2 = np.concatenate([np.zeros(3), x2[:-3]]) * 0.8 + 0.3 * rng.standard_normal(n)
    c2 = case("delay_noise", x2, y2, fs, 512, 256)
    x3 = rng.standard_normal(5000)
    y3 = signal.lfilter(b, a, x3)
    c3 = case("odd_nperseg", x3, y3, 250.0, 301, 75)
    for c in (c1, c2, c3):
        with open(f"{out}/{c['name']}.json", "w") as fh:
            json.dump(c, fh)


if __name__ == "__main__":
    main()
