"""Report writers: figures and tables from results.  Like ``plots/``, this layer sits after the
computing library: it may import ``plots``; nothing in the library imports it."""
