"""The benchmarks behind ``pdnav bench``, with the baselines they time against, kept out of the product modules.

They ship with the package because the ``pdnav bench`` command does (an installed pdnav can time itself on the
robot's own CPU). Each module times one part and returns its figures; the command writes them, with the command
line, date and machine facts, to ``results/<bench>.json`` (:mod:`pdnav_core.bench.results`), which the README cites.

Modules: ``verifier`` (CNN and crops per frame, and the one-resize-per-crop baseline), ``tracker`` (one
world-tracker update), ``planner`` (replanning on an office map), ``acf_small_people`` (ACF with and without
the upsampled octave), ``viewer_page`` (a stand-in for one open viewer page), ``results`` (the results files).
"""
