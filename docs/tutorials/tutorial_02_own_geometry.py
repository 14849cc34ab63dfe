"""
Your own geometry
=================

The same questions for a scenario of your own: where Bob and Eve stand, where the UAV
starts and ends, how long it flies. A :class:`nlpsec.Scenario` checks every field when it
is made, so a scenario that cannot be flown is an error before any solver runs.
"""

# %%
# A scenario of your own
# ----------------------
# Positions are horizontal (x, y) in metres; the altitude ``H`` enters the distances.
import matplotlib.pyplot as plt

import nlpsec

mine = nlpsec.Scenario(
    T=50.0, L=1000, bob=(0.0, 60.0), eve=(120.0, -80.0),
    q_start=(-200.0, 150.0), q_end=(200.0, 150.0),
)
print(f"N = {mine.N} slots; the straight flight is {abs(mine.q_end[0] - mine.q_start[0]):g} m "
      f"of the {(mine.N - 1) * mine.step:g} m the UAV can fly")

# %%
# What cannot be flown is refused, with the reason and the fix:
try:
    mine.replace(T=30.0)
except nlpsec.InfeasibleScenarioError as err:
    print(err)

# %%
# Bad values name the field and the allowed range:
try:
    mine.replace(eps_bob=0.7)
except ValueError as err:
    print(err)

# %%
# Solve it and certify
# --------------------
sca = nlpsec.solve(mine, backend="sca")
nlp = nlpsec.solve(mine, backend="nlp", starts=8)
bound = nlpsec.upper_bound(mine)
for sol in (sca, nlp):
    gap = (bound.value - sol.aesr) / bound.value
    print(f"{sol.backend}: AESR {sol.aesr:.5f}, {sol.status}, certified gap {100 * gap:.3f} %")
print(f"certified upper bound {bound.value:.5f} ({bound.status})")

# %%
fig, ax = plt.subplots(figsize=(5, 4))
for sol, style in ((sca, "--"), (nlp, "-")):
    ax.plot(sol.trajectory[:, 0], sol.trajectory[:, 1], style, label=sol.backend)
ax.plot(*mine.bob, "g^", ms=9, label="Bob")
ax.plot(*mine.eve, "rv", ms=9, label="Eve")
ax.plot(*zip(mine.q_start, mine.q_end), "ks", ms=5)
ax.set_aspect("equal")
ax.set_xlabel("x [m]")
ax.set_ylabel("y [m]")
ax.legend(fontsize=8)
fig.tight_layout()

# %%
# Save it for the harness
# -----------------------
# ``Scenario.to_json`` is the file format of ``--scenario FILE.json`` of both command
# lines, and :meth:`nlpsec.Scenario.from_json` reads it back:
text = mine.to_json()
print(text)
assert nlpsec.Scenario.from_json(text) == mine
