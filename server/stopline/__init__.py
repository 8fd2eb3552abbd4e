"""The stop on its own path (issue #28): a stop line apart from the web tier.

- :mod:`.latch`: the latch in shared memory (an mmap'd file) that the line sets and the
  twin's stepping thread reads before every physics step;
- :mod:`.line`: the stop-line process (stdlib only): ``POST /estop`` on its own port;
- :mod:`.supervisor`: starts the line from the console, restarts it when it dies, and
  turns a latched stop into the console's ESTOP.

Nothing here imports torch, MuJoCo or the web framework: the line process must start in
milliseconds and share nothing with the console's event loop or GIL.
"""
