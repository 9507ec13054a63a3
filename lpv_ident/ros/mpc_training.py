"""
A trained identifier state for the MPC example: ``train_mpc_identifier STATE.npz``.

Flies the identification flight of :mod:`lpv_ident.mpc.closed_loop` and saves the identifier
as the identifier node restores it (``state_file``), so that ``run_pipeline --mpc`` starts the
MPC on a model that has already seen the engine. The identifier is the shipped product mode
with the MPC overlay (``config/identifier.yaml`` then ``config/identifier_mpc.yaml``: the load
as a second input, least squares), or paper mode with the loop's 0.2 % threshold
(``mode='paper'``, the MPC example before product mode worked under feedback).
"""

import argparse

from lpv_ident.identification.config import IdentifierConfig
from lpv_ident.identification.mlos_elm import MLOSELM
from lpv_ident.mpc.closed_loop import (for_mpc_loop, identification_flight, identifier_config,
                                       MPC_DELTA_PCT)
from lpv_ident.ros.stages import IdentifierStage
from lpv_ident.utils.resources import config_dir
from lpv_ident.utils.validation import InputError

MODES = ('product', 'paper')


def mpc_identifier_config(mode: str = 'product') -> IdentifierConfig:
    """Return the identifier of the MPC loop: shipped product mode + overlay, or paper mode."""
    if mode == 'product':
        return for_mpc_loop(IdentifierConfig.from_yaml(config_dir() / 'identifier.yaml'))
    if mode == 'paper':
        return identifier_config()
    raise InputError(f'mode must be one of {MODES}, got {mode!r}')


def save_trained_state(path: str, altitude_m: float = 0.0, seed: int = 0,
                       noise: bool = False, mode: str = 'product') -> int:
    """
    Fly the identification flight and save the identifier state for the identifier node.

    ``noise``: the flight's sensors carry the simulator's 0.2 % noise (seed ``seed``, which
    also draws the fuel dither). The state is saved as
    :class:`lpv_ident.ros.stages.IdentifierStage` does, marked as the end of stream 1, so that
    the node (``state_file``) starts the simulator's stream as a new one. Returns the number
    of training samples.
    """
    identifier = MLOSELM(mpc_identifier_config(mode))
    n = identification_flight(identifier, altitude_m, seed, noise=noise)
    stage = IdentifierStage(identifier)
    stage.guard.restore({'locked': True, 'stream_id': 1, 'last_k': identifier.last_k,
                         'last_stamp_ns': int(round(identifier.last_t_s * 1e9))})
    stage.save(path)
    return n


def main(argv=None) -> None:
    """``train_mpc_identifier STATE.npz [--altitude M] [--noise] [--mode paper]``."""
    parser = argparse.ArgumentParser(description=save_trained_state.__doc__.split('\n\n')[0])
    parser.add_argument('state_file', help='output .npz for the identifier node state_file')
    parser.add_argument('--altitude', type=float, default=0.0, help='altitude, m')
    parser.add_argument('--seed', type=int, default=0, help='dither and noise seed')
    parser.add_argument('--noise', action='store_true', help='0.2 %% sensor noise')
    parser.add_argument('--mode', choices=MODES, default='product',
                        help='product (the shipped identifier with identifier_mpc.yaml) or '
                             f'paper (delta_pct {MPC_DELTA_PCT:g})')
    args = parser.parse_args(argv)
    n = save_trained_state(args.state_file, args.altitude, args.seed, args.noise, args.mode)
    print(f'identifier ({args.mode} mode) trained on {n} samples at {args.altitude:g} m'
          f'{" with noise" if args.noise else ""}, saved to {args.state_file}')


if __name__ == '__main__':
    main()
