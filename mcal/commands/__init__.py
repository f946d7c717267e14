"""The commands of the ``mcal`` command line, one module each with its ``main(args)``: the
command line (:mod:`mcal.cli`) builds the parser and loads only the module of the command
given, so that ``mcal --help`` stays fast and each module imports what it needs at its top.
"""
