"""
A trained identifier state for the MPC example: ``train_mpc_identifier STATE.npz``.

Flies the identification flight of :mod:`lpv_ident.mpc.closed_loop` and saves the identifier
as the identifier node restores it (``state_file``), so that ``run_pipeline --mpc`` starts the
MPC on a model that has already seen the engine.
"""

import argparse

from lpv_ident.identification.mlos_elm import MLOSELM
from lpv_ident.mpc.closed_loop import identification_flight, identifier_config, MPC_DELTA_PCT
from lpv_ident.ros.stages import IdentifierStage


def save_trained_state(path: str, altitude_m: float = 0.0, seed: int = 0) -> int:
    """
    Fly the identification flight and save the identifier state for the identifier node.

    The state is saved as :class:`lpv_ident.ros.stages.IdentifierStage` does, marked as the end
    of stream 1, so that the node (``state_file``) starts the simulator's stream as a new one.
    Returns the number of training samples.
    """
    identifier = MLOSELM(identifier_config())
    n = identification_flight(identifier, altitude_m, seed)
    stage = IdentifierStage(identifier)
    stage.guard.restore({'locked': True, 'stream_id': 1, 'last_k': identifier.last_k,
                         'last_stamp_ns': int(round(identifier.last_t_s * 1e9))})
    stage.save(path)
    return n


def main(argv=None) -> None:
    """``train_mpc_identifier STATE.npz [--altitude M]``: train and save."""
    parser = argparse.ArgumentParser(description=save_trained_state.__doc__.split('\n\n')[0])
    parser.add_argument('state_file', help='output .npz for the identifier node state_file')
    parser.add_argument('--altitude', type=float, default=0.0, help='altitude, m')
    parser.add_argument('--seed', type=int, default=0, help='dither seed')
    args = parser.parse_args(argv)
    n = save_trained_state(args.state_file, args.altitude, args.seed)
    print(f'identifier trained on {n} samples at {args.altitude:g} m, saved to '
          f'{args.state_file} (delta_pct {MPC_DELTA_PCT:g})')


if __name__ == '__main__':
    main()
