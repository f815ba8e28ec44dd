"""``python -m irlx``: the command line."""

from irlx.cli import main

main()
