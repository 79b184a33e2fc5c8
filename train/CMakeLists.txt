# liftkit_train: added by its issue.
