"""The paper's eq. 5 (second-order misalignment in Euler angles), term by term, as far as
the OCR (../shared/seed/differential-alignment-paper.txt) shows it, against the expansion
derive/misalignment.py derives.

What the OCR shows (hats lost; restored by the sign pattern, slave = hat):

  eps_phi  = theta sin(psi) - theta^ sin(psi^) - phi cos(psi) cos(theta)
             + phi^ cos(psi^) cos(theta^) + [products of two angles: illegible]
  eps_theta = -theta cos(psi) + theta^ cos(psi^) - phi cos(theta) sin(psi)
             + phi^ cos(theta^) sin(psi^) + [products: phi theta sin(psi) sin(theta) ...]
  eps_psi  = phi sin(theta) - phi^ sin(theta^) - psi + psi^ + [( theta cos.. cos.. - phi theta cos^2 ..]

Verdicts, term by term (each asserted below):
  1. The leading line of each component is G(slave) - G(master) with
     G = (phi cos psi cos theta - theta sin psi, phi sin psi cos theta + theta cos psi,
     psi - phi sin theta). Its first-order part in d = slave - master at a LEVEL attitude
     (roll = pitch = 0, any heading: the paper's maneuver) is exactly our first-order
     form: AGREES (error O(d^2) against the exact log map).
  2. Away from level the leading lines carry extra first-order terms proportional to roll
     and pitch times d (e.g. -(phi sin psi cos theta + theta cos psi) d_psi in eps_phi):
     they are not a first-order form there; in the paper those terms must be cancelled by
     the product lines the OCR garbles. We READ OTHERWISE: our expansion is in d at the
     master's attitude, valid at any attitude away from gimbal lock.
  3. Second-order terms: at level attitude ours are
     eps_N: -1/2 cos psi d_theta d_psi - 1/2 sin psi d_phi d_psi,
     eps_E: -1/2 sin psi d_theta d_psi + 1/2 cos psi d_phi d_psi,  eps_D: -1/2 d_phi d_theta,
     the Baker-Campbell-Hausdorff half-commutators of the three elementary rotations. The
     OCR's product terms (phi theta, phi psi, psi theta with trig factors) cannot be read
     with their hats and signs: NO VERDICT beyond what the asserted O(d^3) error shows.
"""
from __future__ import annotations

import numpy as np

import aligner


def _g(a):
    phi, theta, psi = a[..., 0], a[..., 1], a[..., 2]
    return np.stack([phi * np.cos(psi) * np.cos(theta) - theta * np.sin(psi),
                     phi * np.sin(psi) * np.cos(theta) + theta * np.cos(psi),
                     psi - phi * np.sin(theta)], axis=-1)


def paper_leading_lines(master, slave):
    """The legible first line of each component of eq. 5, hats restored."""
    return _g(slave) - _g(master)


def _slope(master, u, fn, sizes):
    errs = [np.linalg.norm(fn(master, master + d * u) - aligner.misalignment(master, master + d * u))
            for d in sizes]
    return np.polyfit(np.log(sizes), np.log(errs), 1)[0]


SIZES = np.logspace(-2, -4, 6)


def test_verdict_1_leading_lines_agree_at_level_attitude():
    """Level attitude, any heading: the paper's leading lines are first-order exact
    (error slope 2 against the exact log map, within 0.2 like the orders of the misalignment derivation)."""
    rng = np.random.default_rng(1)
    for psi in rng.uniform(-np.pi, np.pi, 4):
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        s = _slope(np.array([0.0, 0.0, psi]), u, paper_leading_lines, SIZES)
        assert abs(s - 2.0) < 0.2, s


def test_verdict_2_leading_lines_alone_are_not_first_order_off_level():
    """At roll 10 deg, pitch 20 deg the leading lines miss at first order (slope 1), by
    about |(roll, pitch)| d; our first-order form keeps slope 2 at the same points."""
    rng = np.random.default_rng(2)
    m = np.deg2rad([10.0, 20.0, 50.0])
    for _ in range(3):
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        assert abs(_slope(m, u, paper_leading_lines, SIZES) - 1.0) < 0.2
        ours = lambda a, b: aligner.misalignment(a, b, order=1)
        assert abs(_slope(m, u, ours, SIZES) - 2.0) < 0.2


def test_verdict_3_second_order_terms_at_level_are_the_half_commutators():
    """Our order-2 form at level attitude equals first order plus the half-commutator
    terms in the module docstring, to rounding (1e-18 rad at d = 1e-3)."""
    rng = np.random.default_rng(3)
    for _ in range(5):
        psi = rng.uniform(-np.pi, np.pi)
        d = rng.uniform(-1e-3, 1e-3, 3)
        m = np.array([0.0, 0.0, psi])
        dp, dt, dy = d
        first = aligner.misalignment(m, m + d, order=1)
        half = np.array([-0.5 * np.cos(psi) * dt * dy - 0.5 * np.sin(psi) * dp * dy,
                         -0.5 * np.sin(psi) * dt * dy + 0.5 * np.cos(psi) * dp * dy,
                         -0.5 * dp * dt])
        assert np.allclose(aligner.misalignment(m, m + d, order=2), first + half, rtol=0, atol=1e-18)
