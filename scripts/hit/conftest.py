"""pytest settings of scripts/hit's tests: the markers that scripts/test deselects (-m "not torch and not recording")."""


def pytest_configure(config):
    config.addinivalue_line("markers", "torch: needs .venv-hit (PyTorch, onnx: scripts/hit/setup); scripts/test leaves it out")
    config.addinivalue_line("markers", "recording: reads a real recording an environment variable names; scripts/test leaves it out")
