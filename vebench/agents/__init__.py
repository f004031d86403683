"""SAC and DDPG: networks, policies and the actor-critic update with value expansion."""
