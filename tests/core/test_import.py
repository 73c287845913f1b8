import subprocess
import sys


def test_import_is_lazy():
    """``import misseries`` loads neither numba nor numpy; the API loads numpy but not numba."""
    code = (
        "import sys, misseries; assert 'numba' not in sys.modules and 'numpy' not in sys.modules; "
        "misseries.MultiSampleEstimator, misseries.ExactProblem, misseries.RandomWalk; "
        "assert 'numba' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
