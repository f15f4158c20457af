"""Dubins paths in the horizontal plane (Shkel and Lumelsky, "Classification of the Dubins set", 2001):
the shortest of the six words between two headed points and the points along it, for the dynamic
stage's forward guess (:mod:`dynamic_guesses`)."""

from __future__ import annotations

import math

import numpy as np

__all__ = ['shortest_dubins', 'dubins_sample']


def _mod2pi(a):
    return a % (2.0 * math.pi)


def shortest_dubins(q0, q1, rho):
    """The shortest of the six Dubins words from ``(x, y, psi)`` to ``(x, y, psi)`` with turn radius
    ``rho`` (``L``: heading increasing, i.e. to starboard in NED): ``(word, (t, p, q), length)``."""
    dx, dy = q1[0] - q0[0], q1[1] - q0[1]
    D = math.hypot(dx, dy)
    d = D / rho
    th = _mod2pi(math.atan2(dy, dx)) if D > 1e-12 else 0.0
    a, b = _mod2pi(q0[2] - th), _mod2pi(q1[2] - th)
    sa, sb, ca, cb = math.sin(a), math.sin(b), math.cos(a), math.cos(b)
    cab = math.cos(a - b)
    words = {}
    p2 = 2 + d * d - 2 * cab + 2 * d * (sa - sb)
    if p2 >= 0:
        t = math.atan2(cb - ca, d + sa - sb)
        words['LSL'] = (_mod2pi(-a + t), math.sqrt(p2), _mod2pi(b - t))
    p2 = 2 + d * d - 2 * cab + 2 * d * (sb - sa)
    if p2 >= 0:
        t = math.atan2(ca - cb, d - sa + sb)
        words['RSR'] = (_mod2pi(a - t), math.sqrt(p2), _mod2pi(-b + t))
    p2 = -2 + d * d + 2 * cab + 2 * d * (sa + sb)
    if p2 >= 0:
        p = math.sqrt(p2)
        t = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2.0, p)
        words['LSR'] = (_mod2pi(-a + t), p, _mod2pi(-_mod2pi(b) + t))
    p2 = -2 + d * d + 2 * cab - 2 * d * (sa + sb)
    if p2 >= 0:
        p = math.sqrt(p2)
        t = math.atan2(ca + cb, d - sa - sb) - math.atan2(2.0, p)
        words['RSL'] = (_mod2pi(a - t), p, _mod2pi(b - t))
    c = (6 - d * d + 2 * cab + 2 * d * (sa - sb)) / 8
    if abs(c) <= 1:
        p = _mod2pi(2 * math.pi - math.acos(c))
        t = _mod2pi(a - math.atan2(ca - cb, d - sa + sb) + p / 2)
        words['RLR'] = (t, p, _mod2pi(a - b - t + p))
    c = (6 - d * d + 2 * cab + 2 * d * (sb - sa)) / 8
    if abs(c) <= 1:
        p = _mod2pi(2 * math.pi - math.acos(c))
        t = _mod2pi(-a - math.atan2(ca - cb, d + sa - sb) + p / 2)
        words['LRL'] = (t, p, _mod2pi(b - a - t + p))
    word, seg = min(words.items(), key=lambda kv: sum(kv[1]))
    return word, seg, sum(seg) * rho


def _advance(x, y, psi, ch, L, rho):
    if ch == 'S':
        return x + L * math.cos(psi), y + L * math.sin(psi), psi
    sg = 1.0 if ch == 'L' else -1.0
    cx, cy = x - sg * rho * math.sin(psi), y + sg * rho * math.cos(psi)
    psi2 = psi + sg * L / rho
    return cx + sg * rho * math.sin(psi2), cy - sg * rho * math.cos(psi2), psi2


def dubins_sample(q0, word, seg, rho, s):
    """``(x, y, psi)`` at arc lengths ``s`` (sorted) along a Dubins path."""
    lengths = [v * rho for v in seg]
    starts = [0.0, lengths[0], lengths[0] + lengths[1]]
    states = [q0]
    for k in range(2):
        states.append(_advance(*states[k], word[k], lengths[k], rho))
    out = np.zeros((len(s), 3))
    for i, si in enumerate(s):
        k = 2 if si >= starts[2] else (1 if si >= starts[1] else 0)
        out[i] = _advance(*states[k], word[k], min(max(si - starts[k], 0.0), lengths[k]), rho)
    return out
