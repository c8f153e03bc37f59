"""``python -m enginehealth``: the command line, as the ``enginehealth`` console script."""

from enginehealth.cli import main

if __name__ == "__main__":
    main()
