import pathlib
import sys

# The template's module, importable whether or not the package is installed.
sys.path.insert(0, str(pathlib.Path(__file__).parents[1]))
