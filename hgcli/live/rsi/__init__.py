"""KUKA RSI over UDP: the protocol (:mod:`.protocol`), the PC side (:mod:`.endpoint`),
the trajectory player (:mod:`.drive`) and a simulated KR C4 (:mod:`.sim`)."""
