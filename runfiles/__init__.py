"""The files a run leaves behind, and the numbers read from them: APE against ground truth
(``ape``), TUM / g2o / JSON / CSV exports (``export``) and the MCAP recording format
(``recording``). Imports only numpy, mcap, ``contracts`` and ``node``."""
