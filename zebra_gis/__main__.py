"""``python -m zebra_gis``: the ``zebra-gis`` command line."""

from zebra_gis.cli import run

if __name__ == "__main__":
    run()
