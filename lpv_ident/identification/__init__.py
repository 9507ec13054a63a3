"""
The identification core: MLOS-ELM, its configuration and the LPV model it yields.

MLOS-ELM (paper Secs. 3-4), normalization (Eq. 5), the LPV model (Eqs. 8-9) and the k+p
prediction (Eqs. 19-20). Plain numpy and numba; imports no rclpy and nothing of lpv_ident but
:mod:`lpv_ident.utils`.
"""
