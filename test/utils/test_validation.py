"""The shared argument checks: which argument, what was expected, what came."""

from lpv_ident.utils.validation import as_int, as_scalar, InputError
import numpy as np
import pytest


def test_as_int_takes_python_and_numpy_integers_within_the_bound():
    assert as_int('n', 3) == 3 and as_int('n', np.int64(4), low=4) == 4
    assert type(as_int('n', np.int32(7))) is int
    assert as_int('n', -2) == -2


@pytest.mark.parametrize('value, low, message', [
    (True, None, 'n must be an integer, got True'),
    (2.0, None, 'n must be an integer, got 2.0'),
    ('3', 1, "n must be an integer >= 1, got '3'"),
    (0, 1, 'n must be an integer >= 1, got 0'),
    (np.int64(-1), 0, f'n must be an integer >= 0, got {np.int64(-1)!r}'),
])
def test_as_int_names_the_argument_and_what_was_wrong(value, low, message):
    with pytest.raises(InputError) as info:
        as_int('n', value, low)
    assert str(info.value) == message


@pytest.mark.parametrize('value', ['0.5', b'0.5', '1e-3'])
def test_as_scalar_refuses_text_that_float_would_read(value):
    # float('0.5') works, and a config would keep the str: a later product fails far away.
    with pytest.raises(InputError, match=f'r must be a number, got {value!r}'):
        as_scalar('r', value)
    assert as_scalar('r', np.float32(0.5)) == 0.5 and as_scalar('r', 2) == 2.0
