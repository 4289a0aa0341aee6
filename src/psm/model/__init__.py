"""The analytic model of the paper: kinematics, the pointing adjustment, the workspace,
the dynamic model (Appendix A and exact), the transmissibility and the stability of the
loop. No engine is imported here."""
