"""The paper's simulated protocol (`spar bench paper`): HITL data, 7 methods, 2 evaluations."""
