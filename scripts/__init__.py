"""The command-line programs (``uuv-marl <command>``; in a checkout also
``python scripts/<name>.py``). Each module has ``main(argv) -> int``; see :mod:`uuv_marl.cli`.
"""
