"""Speed and scale measurements of the toolkit, run with ``python -m benchmarks``.

Not part of the test suite: nothing here passes or fails a build. Every comparison runs both
sides in the same process with repetitions; see benchmarks/README.md.
"""
