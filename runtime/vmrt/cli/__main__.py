"""`python -m vmrt.cli` is the `vmrt` command."""

from vmrt.cli import main

main()
