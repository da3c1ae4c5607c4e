"""The lab: the experiment at the robot, trial by trial, and what it leaves behind.

- :mod:`~host_ilc.lab.trial`: one trial over a link (upload, sync, arm, play, events);
- the measurements it reads come from :mod:`host_ilc.measurement` (the sources, their interface and the
  alignment to the knot grid), a room of its own that never imports the lab;
- :mod:`~host_ilc.lab.quantise`: voltages as the firmware plays them (output codes, never above Vmax);
- :mod:`~host_ilc.lab.learn`: ``learn``, the ILC loop on a device; :mod:`~host_ilc.lab.reach`: the predicted
  floor before trial 1, and the refusal of a trajectory out of reach; :mod:`~host_ilc.lab.settle`: the robot
  at rest near zero before a trial (the wait with a live source, the check of the frames before knot 0);
  :mod:`~host_ilc.lab.plausible`: whether a trial's measurement can be the DEA's displacement at all;
- :mod:`~host_ilc.lab.excitation`, :mod:`~host_ilc.lab.idrun`: system identification's signals and its
  recording (the fit is :mod:`host_ilc.learning.identify`);
- :mod:`~host_ilc.lab.crawl`: ``crawl``, walking a path cycle by cycle and learning it from run to run;
  :mod:`~host_ilc.lab.paths`: the floor paths; :mod:`~host_ilc.lab.crawl_step`: the built-in
  step reference; :mod:`~host_ilc.lab.crawl_report`: its figure; :mod:`~host_ilc.lab.crawl_start`: the same
  start pose every run (put back by hand);
- :mod:`~host_ilc.lab.rundir`: run directories, written atomically and resumable;
- :mod:`~host_ilc.lab.report`, :mod:`~host_ilc.lab.plotting`: tables and figures;
  :mod:`~host_ilc.lab.report_html`: a finished run as one self-contained HTML page (``report --html``);
- :mod:`~host_ilc.lab.live`: the live view while a run goes on (the hub the loops feed, its web server with
  server-sent events, the Abort that stops a run as Ctrl-C does); its page and the vendored uPlot are the
  package data in ``live_page/``.

May import every room but the command line.
"""
