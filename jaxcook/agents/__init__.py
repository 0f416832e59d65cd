"""Agents and partners: policies with the (params, obs, key) -> action interface, populations, scripted agents."""
