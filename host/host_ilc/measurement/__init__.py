"""The measurement room: where a trial's displacement and the robot's pose come from, with their clocks.

One small interface (:mod:`~host_ilc.measurement.base`): a source's ``collect(timing, link)`` gives a trial's
frames as a :class:`~host_ilc.measurement.base.Measurement` (times in the source's own clock, the
displacement in cm, the sync pulse or the clock offset that places them), which
:func:`~host_ilc.measurement.base.align` puts on the knot grid; a pose source's ``pose(link, after_host)``
gives a :class:`~host_ilc.measurement.pose.Pose` on the host's clock.

- :mod:`~host_ilc.measurement.base`: the interface, the errors, the alignment;
- :mod:`~host_ilc.measurement.sources`: the sources by name (``open_source``, ``open_pose_source``), the
  simulated device's camera and the CSV exports; :mod:`~host_ilc.measurement.motive`: the exports' tables
  (OptiTrack Motive's header rows, column addresses, ``x=`` expressions);
- :mod:`~host_ilc.measurement.natnet`: OptiTrack's live NatNet stream (its decoder, and the displacement and
  pose sources on it); :mod:`~host_ilc.measurement.natnet_expr`: what it measures, the ``x=`` expressions on
  its numbered markers and bodies;
- :mod:`~host_ilc.measurement.emulated`: the robot simulated on the emulated firmware's output (``emu://``);
  :mod:`~host_ilc.measurement.pose`: the pose and the simulated device's pose source;
  :mod:`~host_ilc.measurement.crawl_emu`: the planar robot on the emulated firmware's pins.

It may import the base, the protocol, the robot, the firmware and the device rooms, never the lab, which
uses it (``learn``, ``identify``, ``crawl``); ``tests/test_layers.py`` checks that, and that no two modules
import each other, however indirectly.
"""
