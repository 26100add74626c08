import sys

from pipeline.cli import main

# Guarded: process-pool and Dask workers are spawned and re-import __main__.
if __name__ == "__main__":
    sys.exit(main())
