"""Layer 3, files and people: scenario files, output folders, reports, recording, video, viewer and
the scenario script. Imports only the layers below."""
