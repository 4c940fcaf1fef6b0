# The defaults of PlannerParams (AnnieWAY constants, DARPA numbers). Override any field by name.
{}
