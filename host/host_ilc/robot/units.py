"""Units: the one place where host-ilc converts between unit systems.

The paper (Chi et al., Table 1) states every quantity in **cm, kV, N, s and
kg**.  Those are the units of every file, command-line option and report in
host-ilc:

========================  =========================  ====================
quantity                  user-facing unit           TOML key examples
========================  =========================  ====================
displacement              cm                         ``y`` in CSV files
time                      s                          ``t``, ``--dt``
voltage                   kV                         ``v_max``, ``v_min``
force                     N                          ``zeta``
stiffness                 N/cm                       ``k``, ``k1`` .. ``k3``
damping                   N·s/cm                     ``c1`` .. ``c3``
electromechanical gain    N·cm⁻¹·kV⁻², N·kV⁻²        ``alpha``, ``beta``
mass                      kg                         ``m``
========================  =========================  ====================

Every unit above is coherent with the others **except mass**: Newton's law
``F = m·a`` holds for F in N, m in kg and a in **m/s²**, whereas the model's
displacement is in cm.  Writing the model (paper eq. 3a and 10) with
displacement in cm therefore needs the mass in the coherent unit
``N·s²/cm``::

    1 kg = 1 N·s²/m = 0.01 N·s²/cm

so that ``m·ẍ`` with ``ẍ`` in cm/s² is a force in N.  :func:`mass_kg_to_model`
performs that conversion; it is called exactly once, when a
:class:`~host_ilc.robot.params.DEAParams` builds its state-space model.  The
virtual input ``u`` of eq. 7/14 is then an acceleration in **cm/s²**.

The paper does not say which unit its simulation used for the mass.  The
alternative reading -- the number 0.12 typed into eq. 10 as it stands -- is
equivalent to a mass of 12 kg in host-ilc; ``examples/plant-mass-as-printed.toml``
provides it so that both readings can be compared (see ``docs/reproduction.md``).

The gravitational acceleration used for the paper's friction
``ζ = 0.1·m̃·g`` is :data:`STANDARD_GRAVITY` in m/s², which yields N from kg.
"""

from __future__ import annotations

#: Standard gravity in m/s² (gives N when multiplied by a mass in kg).
STANDARD_GRAVITY = 9.80665

#: One kilogram expressed in the model's coherent mass unit, N·s²/cm.
KG_IN_N_S2_PER_CM = 0.01

#: Centimetres per metre, for readers converting motion-capture data in m.
CM_PER_M = 100.0


def mass_kg_to_model(m_kg: float) -> float:
    """Convert a mass from kg to the model's coherent unit N·s²/cm.

    Parameters
    ----------
    m_kg : float
        Mass in kg (Table 1's unit).

    Returns
    -------
    float
        The same mass in N·s²/cm, so that ``m * xddot`` (xddot in cm/s²) is in N.
    """
    return m_kg * KG_IN_N_S2_PER_CM


def weight_n(m_kg: float) -> float:
    """Weight in N of a mass given in kg (``m·g``)."""
    return m_kg * STANDARD_GRAVITY
