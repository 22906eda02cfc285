"""The scenario: every side's parameters in one TOML file, and its loader (``loader.py``). Both
processes and the command line read it; it imports the parameter declarations of model/,
plant/ and firmware/ and nothing of the command line."""
