"""The anchor view: the ONNX-scored search for the view that best matches the prompt, and its report."""
