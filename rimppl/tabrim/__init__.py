"""TabRIM, the application: the Gibbs machine over noisy tables (``machine``), the noisy-table
protocol behind ``rimppl tabular`` (``protocol``, with its table sources ``datasets``, its
``baselines`` and the locked, resumable ``runfolder``), and the pretraining of the in-project
prior-fitted network behind ``rimppl pretrain-pfn`` (``pretrain``)."""
