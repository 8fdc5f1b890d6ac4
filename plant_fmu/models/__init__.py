"""The plant-side FMUs, one folder per model: interface and build function (``__init__.py``), C
equations (``<model>.c``) and pythonfmu equations (``slave.py``) side by side."""
