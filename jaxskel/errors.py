"""What users can catch: one place for jaxskel's exceptions and warnings."""


class InputError(ValueError):
    """The input cannot be processed as given.

    The message names the call, the problem and the fix.
    """


class ContractionWarning(UserWarning):
    """The contraction stopped before the shape collapsed onto a curve.

    Raised as a warning (never an exception) for inputs such as a flat open sheet, which has no
    volume to contract. The result is still finite and usable.
    """
