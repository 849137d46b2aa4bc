"""The paper's result figures, one module per figure.

- :mod:`.table1`: Table 1 as grouped bars, ours beside the paper's;
- :mod:`.timings`: training and prediction time per fold;
- :mod:`.fig9_verdicts`: Fig. 9, each model's verdicts on the same candidate rectangles;
- :mod:`.fig10`: Fig. 10, accuracy over the n_hidden x lambda grid (surface and heatmap);
- :mod:`.fig11_12`: Figs. 11-12, accuracy against n_hidden at a fixed lambda and against lambda
  at a fixed n_hidden;

with :mod:`.style` (style, model colours and labels from the config's legend, saving) and :mod:`.bars`
(the grouped bars of Table 1 and the timings) shared. The sweep analysis behind Figs. 10-12 is
:mod:`mmdelm.evaluation.sweep_analysis`.

Every ``plot_*`` function writes ``<stem>.png`` (150 dpi) and ``<stem>.svg`` atomically and
returns the written paths; its ``figure_*`` twin returns the figure unsaved. Accuracies are shown
in percent (the sweep frames carry fractions).
"""
