"""The ``taqs`` command line: a thin layer over the library (parse, call, print, exit code)."""
