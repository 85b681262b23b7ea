"""The 100 Hz MPC with integral action (thesis ch. 3) as a deterministic step component.

prediction.py  Sx, Su1, Su (eqs 3.15-3.16) and the cumulative-sum matrix
qp.py          H, f, the bounds and the solve (Clarabel, or DAQP with Clarabel as its fallback)
integral.py    forward-Euler integral action with gain signs from B (sec. 3.4)
schedule.py    how the 0.1 s model fits the 10 ms task: re-plan, rate-consistent first move
limiter.py     exact amplitude and per-period rate limits on the final command
controller.py  one step for one model: integral, QP, limiter, fallback
task.py        MpcTask: activation, model updates, MpcCommand (the contract)
fixed_model.py the lockstep with a given model in place of the DMDc (the true-model runs)
node.py        the real-time process around MpcTask
"""
