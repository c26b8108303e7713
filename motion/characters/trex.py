from pathlib import Path
import mujoco
XML = Path(__file__).with_name("trex.xml")
END_EFFECTORS = ()
FEET = ()
def spec():
    return mujoco.MjSpec.from_file(str(XML))
