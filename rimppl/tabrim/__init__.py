"""TabRIM, the application: Gibbs sampling over the clean values of noisy tables.

- ``data``: tables, the UCI and CSV loaders, splits and the noise protocol, and the
  protocol's table ``sources`` (on the tasks layer, so the conditional models can read tables);
- ``machine``: the ``tabrim`` program (``programs/tabrim.py``) wired to a fitted conditional
  backend and an emission (``rimppl.models.tabular``), and the predictions it makes;
- ``baselines``: the simple methods TabRIM is compared with;
- ``protocol``: the noisy-table protocol behind ``rimppl tabular``: ``config``, one ``seed``,
  the resumable ``runner``, ``stats`` and the ``report``;
- ``pretrain``: pretraining the in-project prior-fitted network behind ``rimppl pretrain-pfn``.

Run folders are :class:`rimppl.files.RunFolder`: locked, their configuration recorded.
"""
