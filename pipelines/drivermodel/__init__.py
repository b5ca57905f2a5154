"""MPC driver model and Active Accelerator Pedal numerics (thesis Chapter 3, Chapter 4, Appendix 2).

Modules: ``vehicle`` (linear vehicle + pedal model, eq 3.1–3.20), ``pedal`` (pedal identification,
eq 3.17, §3.1.2), ``mpc`` (prediction matrices and the least-squares gain, eq 3.21–3.34, and the
closed-loop simulator), ``tasks`` (drive-cycle and car-following tasks, eq 3.35–3.41), ``cycles``
(shipped drive cycles and the §3.3.1 modification), ``sessions`` (simulator-session CSV import and
metrics, eq 3.45), ``fitting`` (Γ_DC/Γ_CF fits, eq 3.46–3.47, sweeps), ``aap`` (decentralised,
cooperative and one-sided cooperative feedback, eq 4.1–4.43), ``nmpc`` (Appendix 2), ``whatif``
(fuel/time what-ifs, pedal-strategy optimisation and the JSON entry point) and ``cli``.
"""
