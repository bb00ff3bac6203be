"""marlguard.tools"""
