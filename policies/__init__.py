"""Policies behind one interface: the FSM reference policy, simple baselines and learned policies."""
