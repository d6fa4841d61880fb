"""Types of the names :mod:`shakerlab` imports on first use (see ``__init__.py``)."""

from shakerlab.drivers import open_backend as open_backend
from shakerlab.drivers.base import RigInterface as RigInterface
from shakerlab.io import read as read
from shakerlab.io import write as write
from shakerlab.report import write_report as write_report
from shakerlab.rig import Rig as Rig
from shakerlab.runfile import RunFile as RunFile
from shakerlab.signals import Channel as Channel
from shakerlab.signals import TimeHistory as TimeHistory
from shakerlab.synth import bundled_target as bundled_target
from shakerlab.twr.frf import FRF as FRF
from shakerlab.twr.indicators import Indicators as Indicators
from shakerlab.twr.indicators import StopCriteria as StopCriteria
from shakerlab.twr.iteration import Replication as Replication
from shakerlab.twr.options import IdentificationOptions as IdentificationOptions
from shakerlab.twr.options import ReplicationOptions as ReplicationOptions
from shakerlab.twr.replicate import replicate as replicate

__version__: str
__all__: list[str]
