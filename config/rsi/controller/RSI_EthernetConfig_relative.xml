<ROOT>
   <!-- Copy to C:\KRC\ROBOTER\Config\User\Common\SensorInterface on the KR C4 and set IP_NUMBER to the PC. RSI_ON(#RELATIVE): RKorr is an increment per cycle. HOLDON=0 on RKorr: a late cycle applies zero (holds position); HOLDON=1 would re-apply the last increment on every late cycle. -->
   <CONFIG>
      <IP_NUMBER>192.168.1.10</IP_NUMBER>   <!-- the PC running rsi_bridge -->
      <PORT>49152</PORT>          <!-- rsi_bridge listens here -->
      <SENTYPE>ImFree</SENTYPE>   <!-- Type in <Sen Type="..."> -->
      <ONLYSEND>FALSE</ONLYSEND>  <!-- the controller expects an answer every cycle -->
   </CONFIG>
   <SEND>
      <ELEMENTS>
         <ELEMENT TAG="DEF_RIst" TYPE="DOUBLE" INDX="INTERNAL" />
         <ELEMENT TAG="DEF_RSol" TYPE="DOUBLE" INDX="INTERNAL" />
         <ELEMENT TAG="DEF_AIPos" TYPE="DOUBLE" INDX="INTERNAL" />
         <ELEMENT TAG="DEF_ASPos" TYPE="DOUBLE" INDX="INTERNAL" />
         <ELEMENT TAG="DEF_Delay" TYPE="LONG" INDX="INTERNAL" />
         <ELEMENT TAG="Digout.o1" TYPE="BOOL" INDX="1" />
         <ELEMENT TAG="Digout.o2" TYPE="BOOL" INDX="2" />
         <ELEMENT TAG="Digout.o3" TYPE="BOOL" INDX="3" />
         <ELEMENT TAG="Digin.i1" TYPE="BOOL" INDX="4" />   <!-- welder: arc established -->
         <ELEMENT TAG="Digin.i2" TYPE="BOOL" INDX="5" />   <!-- welder: process ready -->
         <ELEMENT TAG="Digin.i3" TYPE="BOOL" INDX="6" />   <!-- welder: wire touch -->
      </ELEMENTS>
   </SEND>
   <RECEIVE>
      <ELEMENTS>
         <ELEMENT TAG="RKorr.X" TYPE="DOUBLE" INDX="1" HOLDON="0" />
         <ELEMENT TAG="RKorr.Y" TYPE="DOUBLE" INDX="2" HOLDON="0" />
         <ELEMENT TAG="RKorr.Z" TYPE="DOUBLE" INDX="3" HOLDON="0" />
         <ELEMENT TAG="RKorr.A" TYPE="DOUBLE" INDX="4" HOLDON="0" />
         <ELEMENT TAG="RKorr.B" TYPE="DOUBLE" INDX="5" HOLDON="0" />
         <ELEMENT TAG="RKorr.C" TYPE="DOUBLE" INDX="6" HOLDON="0" />
         <ELEMENT TAG="DiO" TYPE="LONG" INDX="7" HOLDON="1" />
         <ELEMENT TAG="Stop" TYPE="BOOL" INDX="8" HOLDON="1" />
         <ELEMENT TAG="Weld.WFS" TYPE="DOUBLE" INDX="9" HOLDON="1" />   <!-- wire feed, m/min -->
         <ELEMENT TAG="Weld.I" TYPE="DOUBLE" INDX="10" HOLDON="1" />    <!-- current, A -->
         <ELEMENT TAG="Weld.U" TYPE="DOUBLE" INDX="11" HOLDON="1" />    <!-- voltage, V -->
      </ELEMENTS>
   </RECEIVE>
</ROOT>
