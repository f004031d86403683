"""The suites of the study as data files (``*.toml``); this folder is installed as the package
``vebench.suites`` so that an installed vebench finds them (`vebench.suite.suites_dir`)."""
