"""The `ddtrack` command line: `main.py` builds the parser, every other module is one command."""
