import pathlib
import sys

# The suite tests the working tree, also when pytest is started from elsewhere.
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
