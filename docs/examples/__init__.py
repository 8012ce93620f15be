"""Worked plug-in examples, importable as ``--plugin uuv_marl.examples.<name>`` (or, in a
checkout, ``--plugin docs/examples/<name>.py``). Importing one registers its components.
"""
