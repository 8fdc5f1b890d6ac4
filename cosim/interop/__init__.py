"""Other importers and formats: SSP (:mod:`cosim.interop.ssp`), libcosim (:mod:`cosim.interop.libcosim`),
and the C FMI hosts (:mod:`cosim.interop.c_host`, sources in ``host/``)."""
