"""TabRIM, the application: the Gibbs machine over noisy tables, the noisy-table protocol, and
the pretraining of the in-project prior-fitted network."""
