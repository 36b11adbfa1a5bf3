"""What a run prints on rank 0: a progress line every few seconds and the summary table."""

import time


class Progress:
    """Prints one line every ``every`` seconds of wall time (rank 0 only).

    Parameters
    ----------
    every : float
        Seconds between lines; 0 disables.
    root : bool
        Whether this rank prints.
    """

    HEADER = (f"{'step':>7} {'PV':>9} {'P_inj/Pa':>11} {'S':>7} {'invaded':>8} "
              f"{'couple':>6} {'ksp':>5} {'snes':>5} {'open':>6} {'wall/s':>8}")

    def __init__(self, every, root):
        self.every, self.root = every, root
        self.last = time.perf_counter()
        self.header_done = False

    def after_step(self, driver):
        """A line if ``every`` seconds have passed since the last (an observer of the run
        driver)."""
        sim = driver.sim
        now = time.perf_counter()
        if not self.root or self.every <= 0 or now - self.last < self.every:
            return
        self.last = now
        if not self.header_done:
            print(self.HEADER, flush=True)
            self.header_done = True
        s = sim.record.series
        print(f"{sim.step:>7d} {s['PV'][-1]:>9.4f} {s['P_inj'][-1]:>11.5g} {s['S'][-1]:>7.4f} "
              f"{s['n_invaded'][-1]:>8d} {s['coupling_its'][-1]:>6d} {s['ksp_its'][-1]:>5d} "
              f"{s['snes_its'][-1]:>5d} {s['n_open'][-1]:>6d} {now - sim.clock.wall0:>8.1f}",
              flush=True)


ROWS = (
    ("steps", "steps", "d"),
    ("percolated", "percolated", ""),
    ("S_p", "saturation at percolation S_p", ".4f"),
    ("PV_p", "pore volumes at percolation PV_p", ".4f"),
    ("T_p", "time at percolation T_p (s)", ".6g"),
    ("P_p", "P_inj at percolation P_p (Pa)", ".6g"),
    ("P_avg", "time-averaged P_inj (Pa)", ".6g"),
    ("P_std", "std of P_inj (Pa)", ".6g"),
    ("n_haines", "Haines jumps", "d"),
    ("haines_pores_mean", "mean pores invaded per jump", ".4g"),
    ("M_p", "pores invaded at percolation M_p", "d"),
    ("D_mass", "mass-radius dimension D_mass", ".4f"),
    ("trapped_fraction", "trapped / invaded at percolation", ".4f"),
    ("u_max", "max node displacement (m)", ".4g"),
    ("n_open_max", "max open contacts", "d"),
    ("open_cluster_max", "largest open-contact cluster", "d"),
    ("Ca", "capillary number Ca", ".4g"),
    ("Mo", "viscosity ratio Mo", ".4g"),
    ("Fs_Fsk", "seepage / skeletal force Fs/Fsk", ".4g"),
    ("Fc_Fsk", "capillary / skeletal force Fc/Fsk", ".4g"),
    ("volume_error_max", "max volume balance error", ".2e"),
    ("couple_maxed", "steps at couple_max_it", "d"),
    ("couple_newton", "steps by the coupled Newton", "d"),
    ("couple_snapped", "of those, snaps past a path's end", "d"),
    ("wall_s", "wall time (s)", ".1f"),
    ("ranks", "ranks", "d"),
)


def summary_table(cfg, summary, record=None):
    """The end-of-run table as text."""
    width = max(len(label) for _, label, _ in ROWS)
    lines = [f"summary of {cfg.name} ({cfg.Nx} x {cfg.Ny}, lam = {cfg.lam}, seed = {cfg.seed})"]
    for key, label, fmt in ROWS:
        v = summary.get(key)
        text = format(v, fmt) if fmt and v is not None else str(v)
        lines.append(f"  {label:<{width}}  {text}")
    return "\n".join(lines)
