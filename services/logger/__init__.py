"""The MCAP logger: session writer and reader (also used by offline simulation), recovery, the node.

    from services.logger import McapSessionWriter, McapSessionReader

    with McapSessionWriter("session.mcap") as writer:
        writer.write("empc/drives/d1/measurement", measurement)
    for logged in McapSessionReader("session.mcap").messages():
        logged.topic, logged.log_time, logged.message
"""

from services.logger.reader import LoggedMessage, McapSessionReader
from services.logger.recover import RecoveryReport, recover
from services.logger.writer import McapSessionWriter

__all__ = ["LoggedMessage", "McapSessionReader", "McapSessionWriter", "RecoveryReport", "recover"]
