import torch as th

# Single-threaded torch: deterministic kernels, and fair on a 2-core machine
th.set_num_threads(1)
