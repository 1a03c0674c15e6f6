import jaxskel


def test_the_public_names_are_there_and_star_import_gives_them():
    assert len(set(jaxskel.__all__)) == len(jaxskel.__all__)
    assert all(hasattr(jaxskel, name) for name in jaxskel.__all__)
    space: dict = {}
    exec("from jaxskel import *", space)
    assert {"skeletonize", "History", "TuneResult", "InputError"} <= set(space)
    assert issubclass(jaxskel.InputError, ValueError)
