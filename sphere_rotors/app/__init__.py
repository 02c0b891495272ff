"""Layer 4, people: reports, recording, video, viewer, and the scripts ``play``, ``demo`` and
``view``; the files they read and write are the file foundation's (:mod:`sphere_rotors.io`).
Imports only the layers below."""
