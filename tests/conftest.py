import torch as th

# Single-threaded torch: deterministic kernels, and fair on a 2-core machine
th.set_num_threads(1)


#: The modules whose tests run longest (each a minute or near it: subprocess grids, SB3's suite, whole runs), sent to
#: the two test workers first so that no worker is left alone with a long test at the end of `make test`
LONG_FIRST = (
    "test_sb3_suite.py",
    "test_reproduce_grid.py",
    "test_compare.py",
    "test_resume.py",
    "test_zoo.py",
    "test_learning.py",
    "test_examples.py",
)


def pytest_collection_modifyitems(session, config, items):
    def rank(item):
        name = item.path.name
        return LONG_FIRST.index(name) if name in LONG_FIRST else len(LONG_FIRST)

    items.sort(key=rank)  # stable: the order within a module, and of every other module, is kept
