"""The plant-emulator node: services.plants' PMSM drive behind the bus, lockstep or realtime.

- ``node``      the loop: measurement, command (or the safe state), one drive period, truth
- ``commands``  ``empc serve emulator pmsm --drive ID --mode lockstep|realtime``
"""
