"""The aggregated (single-bus) grid path: ``pack`` (scenarios → kernel rows) → ``simulate``
(the compiled batch kernel :mod:`dcffr.kernels.aggregate` → :class:`~dcffr.results.BatchResult`).
``reference`` is the same physics in plain numpy, for reading and for the tests."""
