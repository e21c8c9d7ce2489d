"""`python -m evofeat ...`: the same command line as the `evofeat` script."""

from evofeat.cli import main

if __name__ == "__main__":
    main()
