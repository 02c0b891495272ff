"""Layer 3, the file foundation of the front ends and the batch layer: all-or-nothing output
folders and the plan and command tables (:mod:`~sphere_rotors.io.outputs`), atomic writes
(:mod:`~sphere_rotors.io.atomic`), strict JSON (:mod:`~sphere_rotors.io.jsonio`), the one number
and table formatter (:mod:`~sphere_rotors.io.markdown`), scenario files
(:mod:`~sphere_rotors.io.scenario_files`), files read from untrusted places
(:mod:`~sphere_rotors.io.untrusted`) and the command-line argument types
(:mod:`~sphere_rotors.io.arguments`). Imports only the planning and simulation layers; ``app/``
(the front ends), ``batch/`` and ``reproduction/`` stand on it."""
