"""The fmpy master (cosim.master): what it accepts."""


def test_cosimulate_takes_every_form_of_sigma(short_fmus):
    """The master's parse_sigma now goes through as_sigma too (it failed on a "samples" key before)."""
    from cosim.master import cosimulate

    res = cosimulate(short_fmus["plant.fmu"], short_fmus["regulator.fmu"], {"per_sample": [1, 1, 2], "samples": 3},
                     progress=False)
    assert res.sigma.tolist() == [1, 1, 2]
