"""Packaging for text2mesh: text-driven neural stylization of triangle meshes."""

from setuptools import find_packages, setup

setup(
    name="text2mesh",
    version="0.1.0",
    description="Text-driven neural stylization of 3D meshes (after Text2Mesh, CVPR 2022), CPU or GPU.",
    long_description=open("README.md", encoding="utf-8").read(),
    long_description_content_type="text/markdown",
    python_requires=">=3.10",
    packages=find_packages(include=["text2mesh", "text2mesh.*"]),
    py_modules=["cli"],
    include_package_data=True,
    package_data={"text2mesh.encoders.demo": ["*.json", "*.safetensors", "*.md"]},
    install_requires=[
        "torch",
        "torchvision",
        "open_clip_torch",
        "open3d",
        "onnx",
        "onnxruntime",
        "trimesh",
        "xatlas",  # UV unwrapping of the textured outputs
        "pycollada",  # trimesh's Collada (.dae, .zae) reader
        "lxml",  # trimesh's 3MF and 3DXML readers
        "networkx",  # trimesh's scene graphs (archives, 3MF)
        "huggingface_hub",  # open_clip's weight cache, resolved offline
        "numpy",
        "scipy",
        "tqdm",
        "matplotlib",
        "pillow",
        "safetensors",
        "ray",  # batch: many runs across processes and machines
        "pyyaml",  # batch: YAML jobs files
    ],
    extras_require={
        "dev": ["pytest", "hypothesis", "pytest-timeout", "pytest-xdist"],
        # `app`, the web app (cli.py app): kept out of the plain install, which it would double in size
        "app": ["gradio==6.34.0", "gradio_client==2.7.2"],
        # `docs`, the site (make docs): Sphinx with Markdown pages (MyST) and the Furo theme
        "docs": ["sphinx==9.0.4", "myst-parser==5.2.1", "furo==2025.12.19"],
    },
    entry_points={"console_scripts": ["text2mesh=cli:main"]},
)
