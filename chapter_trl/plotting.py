"""matplotlib for files: the Agg backend (no display on these machines, nor in a study's
workers), imported only when a figure is drawn."""


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
