# liftkit_eval: added by its issue.
