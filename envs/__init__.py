"""Urban Gymnasium environments on highway-env (registered by ``import annieway_gym``)."""
