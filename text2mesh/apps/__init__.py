"""Front ends that run the text2mesh command from other programs (the Blender add-on); text2mesh itself
imports none of them."""
