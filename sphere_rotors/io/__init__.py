"""Layer 3, the file foundation of the front ends and the batch layer: all-or-nothing output
folders and the plan and command tables (:mod:`~sphere_rotors.io.outputs`), atomic writes
(:mod:`~sphere_rotors.io.atomic`), strict JSON (:mod:`~sphere_rotors.io.jsonio`), the one number
and table formatter (:mod:`~sphere_rotors.io.markdown`), scenario files
(:mod:`~sphere_rotors.io.scenario_files`), files read from untrusted places
(:mod:`~sphere_rotors.io.untrusted`), the command-line argument types
(:mod:`~sphere_rotors.io.arguments`) and progress reports on a terminal or a log
(:mod:`~sphere_rotors.io.progress`). Imports only the planning and simulation layers; ``app/``
(the front ends), ``batch/`` and ``reproduction/`` stand on it."""
