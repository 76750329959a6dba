"""Periodic surface profiles h(x) of one period W (docs/theory.md §2).

A profile is a finite Fourier series, which covers the sinusoid of SPEC §2 and any
user profile given by coefficients or by sampled points of one period.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FourierProfile:
    """h(x) = Σ_k a_k cos(2πkx/W) + b_k sin(2πkx/W), k = 1..n (zero mean), µm."""

    width: float
    a: tuple[float, ...] = ()
    b: tuple[float, ...] = ()

    @classmethod
    def sinusoid(cls, rms: float, width: float, peak_up: bool) -> "FourierProfile":
        """Sinusoid of given RMS (amplitude √2·RMS) with its extremum at x = W/2.

        ``peak_up=True`` puts the maximum at W/2 (slave peak); ``False`` the minimum
        (master asperity tip).
        """
        amp = np.sqrt(2.0) * rms
        return cls(width, a=((-amp if peak_up else amp),), b=(0.0,))

    @classmethod
    def from_samples(cls, y: np.ndarray, width: float) -> "FourierProfile":
        """Trigonometric interpolant of equally spaced samples of one period."""
        y = np.asarray(y, float)
        n = len(y)
        c = np.fft.rfft(y - y.mean()) / n
        kmax = (n - 1) // 2
        a = tuple(2 * c[1 : kmax + 1].real)
        b = tuple(-2 * c[1 : kmax + 1].imag)
        return cls(width, a, b)

    @property
    def is_flat(self) -> bool:
        return not any(self.a) and not any(self.b)

    def __call__(self, x, nu: int = 0) -> np.ndarray:
        """The profile or its nu-th derivative d^nu h / dx^nu at x (µm)."""
        x = np.asarray(x, float)
        out = np.zeros_like(x)
        for k, (ak, bk) in enumerate(zip(self.a, self.b), start=1):
            w = 2 * np.pi * k / self.width
            ph = w * x + nu * np.pi / 2  # d/dx cos(wx) = w cos(wx + π/2)
            out += w**nu * (ak * np.cos(ph) + bk * np.sin(ph))
        return out

    def extremes(self) -> tuple[float, float]:
        """(min, max) of h over one period, to round-off."""
        if self.is_flat:
            return 0.0, 0.0
        x = np.linspace(0, self.width, 4097)[:-1]
        y = self(x)
        res = []
        for i in (np.argmin(y), np.argmax(y)):
            xi = x[i]
            for _ in range(30):  # Newton on h'(x) = 0 from the best sample
                d2 = self(xi, 2)
                if d2 == 0:
                    break
                step = self(xi, 1) / d2
                xi -= step
                if abs(step) < 1e-15 * self.width:
                    break
            res.append(float(self(xi)))
        return min(res[0], y.min()), max(res[1], y.max())
