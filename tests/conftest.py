"""The tests' process as the command lines run: OpenBLAS single-threaded unless the environment
says otherwise (ehd_reduced sets it when imported before numpy; a test module imports numpy first)."""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
