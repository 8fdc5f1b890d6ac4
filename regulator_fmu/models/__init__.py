"""The regulator FMU: interface and build function, C equations and pythonfmu equations side by side."""
