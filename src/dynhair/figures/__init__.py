"""Pictures of intermediate results (the paper's Figs. 5–6 slices, predicted strands): drawing
only, from arrays that the algorithms or the evaluation computed.
"""
