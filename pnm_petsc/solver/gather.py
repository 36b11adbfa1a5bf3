"""A simulation's fields by name: this rank's block, or the whole field on rank 0 in the run
file's names and shapes (for what a caller asked for: the API's states and in-memory runs,
the verification's results). The time loop never gathers; the run file is written block by
block (:mod:`.fieldio`).
"""

import numpy as np

#: Pore fields ``(Nx, Ny)``, node fields ``(Nx+1, Ny+1, 2)`` and the x- and y-edge
#: components of the node fields ``r`` and ``open``: ``r_x``/``open_x`` ``(Nx, Ny+1)``,
#: ``r_y``/``open_y`` ``(Nx+1, Ny)``.
PORE_FIELDS = ("s", "p", "trapped", "t_invaded", "invaded", "V")
NODE_FIELDS = ("u", "r", "r0", "open")
EDGE_FIELDS = ("r_x", "r_y", "open_x", "open_y")
#: Fields that are 0/1 flags (int8 when gathered).
FLAGS = ("trapped", "invaded", "open", "open_x", "open_y")


def check_names(names):
    """KeyError naming the known fields for an unknown name (before any communication)."""
    for name in names:
        if name not in PORE_FIELDS + NODE_FIELDS + EDGE_FIELDS:
            raise KeyError(f"no field {name!r} (pores: {', '.join(PORE_FIELDS)}; nodes: "
                           f"{', '.join(NODE_FIELDS)}; edges: {' '.join(EDGE_FIELDS)})")


def owned(sim):
    """This rank's blocks: ``(pores, nodes)``, pore arrays ``(nx, ny)`` and node arrays
    ``(2, nnx, nny)`` (the snapshot's fields, the invasion times, the invaded mask, the pore
    volumes and the initial radii)."""
    pores, nodes = sim.fields()
    pores = {**pores, "t_invaded": sim.state.t_invaded, "V": sim.state.V,
             "invaded": sim.state.invaded.astype(np.int8)}
    return pores, {**nodes, "r0": sim.radii.r0}


def gather(sim, names):
    """The named fields of the whole network on rank 0 (None elsewhere); collective.

    Parameters
    ----------
    sim : Simulation
    names : sequence of str
        See :data:`PORE_FIELDS`, :data:`NODE_FIELDS`, :data:`EDGE_FIELDS`.

    Returns
    -------
    dict
        ``name -> array`` in global ``[i, j]`` order (flags as int8); the values are None
        on ranks other than 0.
    """
    check_names(names)
    pores, nodes = owned(sim)
    lat, out, full_nodes = sim.lat, {}, {}
    for name in names:
        base, _, edge = name.partition("_")
        if name in pores:
            full = lat.gather_pores(np.asarray(pores[name], dtype=float))
        else:
            if base not in full_nodes:
                full_nodes[base] = lat.gather_nodes(np.asarray(nodes[base], dtype=float))
            full = full_nodes[base]
            # the run file's edge arrays: x-edges (Nx, Ny+1), y-edges (Nx+1, Ny)
            if full is not None and edge:
                full = full[:-1, :, 0] if edge == "x" else full[:, :-1, 1]
        if full is not None:
            full = full.astype(np.int8) if name in FLAGS else np.ascontiguousarray(full)
        out[name] = full
    return out


__all__ = ["EDGE_FIELDS", "FLAGS", "NODE_FIELDS", "PORE_FIELDS", "check_names", "gather",
           "owned"]
